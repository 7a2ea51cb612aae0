"""Figures of a stored session: the paper's Fig. 10 (average reward per generation) beside
Fig. 9-style paths (an early, a failing and the final path) on the toy's regions (Fig. 6)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.fileio import write_figure


def session_rewards(store: Any, session_id: int) -> tuple[list[int], list[float], list[float]]:
    """Per told generation: (generation, mean reward -f of its real rollouts, its standard deviation)."""
    gens, means, sds = [], [], []
    by_gen: dict[int, list[float]] = {}
    for r in store.rollouts(session_id):
        if r.f is not None:
            by_gen.setdefault(r.gen, []).append(-r.f)
    for g in sorted(by_gen):
        v = np.asarray(by_gen[g])
        gens.append(g)
        means.append(float(v.mean()))
        sds.append(float(v.std()))
    return gens, means, sds


def plot_session(store: Any, session_id: int, out: str | Path) -> None:
    """Write the session figure (PNG) to ``out``."""

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.policy.spline import Policy

    rec = store.session(session_id)
    rollouts = [r for r in store.rollouts(session_id) if r.status == "done"]
    if not rollouts:
        raise KnitcapError(f"session {session_id} has no finished rollouts to plot")
    generations = [g for g in store.generations(session_id) if g.told]
    fig, (ax_r, ax_p) = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
    gens, means, sds = session_rewards(store, session_id)
    m, s = np.asarray(means), np.asarray(sds)
    ax_r.fill_between(gens, m - s, m + s, color="#9fc5e8", alpha=0.6, label="± 1 SD")
    ax_r.plot(gens, m, "o-", color="#0b5394", label="average reward −f")
    from matplotlib.ticker import MaxNLocator

    ax_r.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_r.set_xlabel("generation")
    ax_r.set_ylabel("average reward (−f)")
    ax_r.set_title(f"session {session_id}: average reward per generation (cf. Fig. 10)")
    ax_r.grid(alpha=0.3)
    ax_r.legend(loc="lower right", fontsize=8)

    # Fig. 9: the first path, a path with too much contact (the earliest failure before the end of
    # the path, Fig. 9(a)), a path with too little (a failure at the release, theta_fail = pi,
    # Fig. 9(b)) and the optimised one (Fig. 9(c)); each failing path is another rollout than the first.
    early = rollouts[0]
    failed = [r for r in rollouts[1:] if r.outcome == "failed" and r.theta_fail is not None]
    too_low = min(
        (r for r in failed if r.theta_fail < np.pi - 1e-9), key=lambda r: r.theta_fail, default=None
    )
    too_high = next((r for r in failed if r.theta_fail >= np.pi - 1e-9), None)
    paths: list[tuple[Any, str, str]] = [
        (np.asarray(early.controls), "#e69138", f"first (rollout 0, {early.outcome})")
    ]
    if too_low is not None:
        paths.append(
            (
                np.asarray(too_low.controls),
                "#c27ba0",
                f"too low (rollout {too_low.rollout_index}, fails at θ {too_low.theta_fail:.2f})",
            )
        )
    if too_high is not None:
        paths.append(
            (
                np.asarray(too_high.controls),
                "#999999",
                f"too high (rollout {too_high.rollout_index}, fails at the release)",
            )
        )
    final = generations[-1].mean
    label = "final mean" + (" (solved)" if rec.solved else "")
    paths.append((np.asarray(final), "#1155cc", label))
    if rec.world == "toy":
        from knitcap.worlds.toy import ToyGeometry, plot_regions

        geometry = ToyGeometry.from_dict(rec.world_details["geometry"])
        plot_regions(geometry, paths, ax=ax_p)
    else:
        for controls, colour, name in paths:
            t, phi = Policy(controls).path(400)
            ax_p.plot(t, phi, color=colour, linewidth=2, label=name)
        ax_p.set_xlim(0, np.pi)
        ax_p.set_ylim(0, np.pi / 2)
        ax_p.set_xlabel("θ (rad)")
        ax_p.set_ylabel("φ (rad)")
        ax_p.legend(fontsize=8)
    ax_p.set_title(f"paths in the (θ, φ) plane (cf. Fig. 9), world {rec.world}")
    write_figure(fig, out, dpi=110)
