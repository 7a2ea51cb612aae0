"""Figures of the learner studies: solved fraction against rollouts (as the paper's Fig. 8), the
median against a world parameter, a gallery of family members, and what the failure-structure
learner knows during one session. Every figure is written atomically as PNG."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.fileio import write_bytes_atomic
from knitcap.studies.learner_runs import BUDGET, LEARNERS

COLOURS = {
    "paper": "#1f77b4",
    "failure": "#d62728",
    "failure-window": "#ff9896",
    "none": "#7f7f7f",
    "lq": "#2ca02c",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path, dpi: int = 110) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _pyplot().close(fig)
    write_bytes_atomic(buf.getvalue(), path)


def colour(learner: str) -> str:
    """The colour of a learner (a variant ``failure[...]`` takes its base's)."""
    return COLOURS.get(learner.split("[", 1)[0], "#9467bd")


def label(learner: str) -> str:
    """A learner's legend text."""
    base = learner.split("[", 1)[0]
    return LEARNERS.get(base, base) + learner[len(base) :]


def plot_curves(
    curves: Sequence[tuple[str, str, str, Sequence[float]]],
    path: Path,
    title: str,
    max_rollouts: int = BUDGET,
) -> None:
    """Solved fraction against real rollouts, one panel per condition: ``curves`` holds (panel
    label, group, learner, rollouts to solve with NaN = unsolved)."""
    plt = _pyplot()
    conds: dict[str, list[tuple[str, Sequence[float]]]] = {}
    for lbl, _group, learner, values in curves:
        conds.setdefault(lbl, []).append((learner, values))
    n = max(1, len(conds))
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False, constrained_layout=True
    )
    grid = np.arange(0, max_rollouts + 1)
    for ax, (lbl, sts) in zip(axes.flat, conds.items(), strict=False):
        for learner, values in sts:
            v = np.asarray(values, dtype=float)
            frac = [(v <= g).mean() if v.size else math.nan for g in grid]
            ax.step(grid, frac, where="post", color=colour(learner), label=f"{label(learner)} ({v.size})")
        ax.set_title(lbl, fontsize=9)
        ax.set_xlim(0, max_rollouts)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("real rollouts")
        ax.set_ylabel("sessions solved")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def plot_medians(
    panels: Sequence[tuple[str, str, dict[str, list[tuple[float, float, float, float]]]]],
    path: Path,
    title: str,
    max_rollouts: int = BUDGET,
) -> None:
    """Median rollouts to solve against a world parameter, per learner, one panel per parameter:
    ``panels`` holds (x-axis label, x tick format, {learner: [(x, median, lower, upper)]}) with
    the 95 % order-statistic interval of the median; a median above the budget is drawn at the
    budget with an open marker."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        1, len(panels), figsize=(5.0 * len(panels), 3.6), squeeze=False, constrained_layout=True
    )
    for ax, (xlabel, _fmt, series) in zip(axes.flat, panels, strict=True):
        learners = list(series)
        width = 0.0
        for i, learner in enumerate(learners):
            pts = series[learner]
            if not pts:
                continue
            xs = np.array([p[0] for p in pts])
            if len(xs) > 1:
                width = float(np.min(np.diff(np.sort(xs)))) * 0.08
            x = xs + (i - (len(learners) - 1) / 2) * width
            cap = float(max_rollouts) + 10
            med = np.array([min(p[1], cap) for p in pts])
            lo = np.array([min(p[2], cap) for p in pts])
            hi = np.array([min(p[3], cap) for p in pts])
            c = colour(learner)
            ax.errorbar(
                x, med, yerr=[med - lo, hi - med], color=c, marker="o", capsize=3, label=label(learner)
            )
            over = med >= cap
            if over.any():
                ax.plot(x[over], med[over], "o", mfc="white", mec=c)
        ax.axhline(max_rollouts, color="#999999", lw=0.8, ls=":")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("median rollouts to solve")
        ax.set_ylim(0, max_rollouts + 25)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def plot_family_gallery(worlds: Sequence[Any], path: Path, title: str) -> None:
    """Members of the toy family: the early-failure region (red), the band (green), the ceiling's
    dip of the upper edge, and the deepest 6-point path (blue, :func:`band_slack`)."""
    from knitcap.policy.spline import Policy
    from knitcap.worlds.toy_family import band_slack

    plt = _pyplot()
    n = len(worlds)
    cols = min(6, max(1, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.0 * cols, 2.3 * rows), squeeze=False, constrained_layout=True
    )
    th = np.linspace(0.0, math.pi, 400)
    for ax, w in zip(axes.flat, worlds, strict=False):
        g = w.geometry
        lo, hi = g.lower(th), g.upper(th)
        ax.fill_between(th, 0, lo, color="#e06666", alpha=0.5, lw=0)
        ax.fill_between(th, lo, hi, color="#6aa84f", alpha=0.6, lw=0)
        if g.ceiling is not None:
            ax.plot(th, g.center(th) + g.half_width, color="#38761d", lw=0.7, ls="--")
        x, _ = band_slack(6, g)
        ax.plot(th, Policy(x).phi(th), color="#1f4e9c", lw=1.2)
        p = w.parameters
        noise = f"noise {100 * p['label_noise']:.0f} %"
        ceiling = ", ceiling" if p["second_mode"] else ""
        head = f"#{p['world']}: h {p['half_width']:.3f}, σ_d {p['sigma_delay']:.2f}"
        ax.set_title(f"{head}, {noise}{ceiling}", fontsize=7)
        ax.set_xlim(0, math.pi)
        ax.set_ylim(0, math.pi / 2)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    _save(fig, path, dpi=90)


def plot_model_state(
    path: Path, seed: int = 3, generations: Sequence[int] = (1, 2, 3), world: Any = None
) -> None:
    """What the failure-structure learner (delay attribution) knows after some generations of one
    session on the toy (default) or ``world``: credible early failures (red, thick where their
    cause binds), failures set aside (grey), failures at the release (orange), credible successes
    (blue), the safe envelope (black dashes), the bound the next probe keeps (grey line), the next
    probe (purple) and the CMA mean (green), on the world's regions (Fig. 6)."""
    from knitcap.learn.config import SessionConfig, SurrogateSpec
    from knitcap.learn.session import LearningSession
    from knitcap.learn.surrogates.failure_lp import lowest_safe_path
    from knitcap.worlds.toy import ToyWorld, plot_regions

    plt = _pyplot()
    w = world if world is not None else ToyWorld()
    spec = SurrogateSpec.of("failure-structure")
    s = LearningSession.create(w, SessionConfig(seed=int(seed), surrogate=spec, stop_rule="budget"))
    fig, axes = plt.subplots(
        1, len(generations), figsize=(5.0 * len(generations), 3.8), squeeze=False, constrained_layout=True
    )
    for ax, upto in zip(axes.flat, generations, strict=True):
        s.run(max_generations=upto - s.generation)
        m = s.surrogate.model
        assert m is not None
        m.refresh()
        plot_regions(w.geometry, ax=ax)
        th = m.theta
        for i in range(m.size):
            failed, early = m.label[i] == 0, m.theta_fail[i] < math.pi - 1e-9
            colour = "#1f4e9c" if not failed else ("#c00000" if early else "#e69138")
            if not m.credible[i]:
                colour = "#888888"
            ax.plot(th, m.paths[i], color=colour, lw=0.6, alpha=0.55, ls="-" if m.credible[i] else ":")
            if i in m.cause:
                sel, _w, binds = m.cause[i]
                idx = sel[binds]
                ax.plot(th[idx], m.paths[i][idx], ".", color="#c00000", ms=2.5)
        env = m.filled()
        if env is not None:
            ax.plot(th, env, "k--", lw=1.2, label="safe envelope")
        lb = m.lower_bounds()
        ax.plot(th, np.where(np.isfinite(lb), lb, np.nan), color="#555555", lw=1.0, label="the probe's bound")
        probe = lowest_safe_path(m, objective=m.params.objective)
        if probe is not None:
            ax.plot(th, m.path(probe)[0], color="#7b2fbf", lw=2.0, label="next probe")
        ax.plot(th, m.path(s.mean)[0], color="#2ca02c", lw=2.0, label="CMA mean")
        ax.set_title(
            f"after {s.generation} generation(s), {m.size} rollouts; delay σ ≈ {m.delay.mean_sigma:.2f} rad",
            fontsize=9,
        )
        ax.legend(fontsize=6, loc="upper right")
    _save(fig, path)
