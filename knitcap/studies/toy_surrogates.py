"""Many learning sessions on the toy world, one per seed, per surrogate and tube half-width: the
calibration of docs/toy-world.md and the comparison of docs/results/learners-toy.md (§VII-B).

    knitcap study toy-surrogates --sessions 1000 --surrogates none,preselect,replace,lq \\
        --out docs/results/learners-toy

writes ``<out>.csv`` (one row a session) and ``<out>.json`` (one summary a learner). Sessions
run without a store (nothing to resume), one process, seeds ``seed0 .. seed0 + sessions - 1``, the
paper's configuration (``SessionConfig``'s defaults) with the given surrogate and N.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.fileio import write_bytes_atomic, write_figure, write_json_atomic
from knitcap.learn.config import SessionConfig
from knitcap.learn.session import LearningSession
from knitcap.studies.stats import wilson
from knitcap.worlds.toy import ToyGeometry, ToyWorld


def run_sessions(
    world: Any, config: SessionConfig, seeds: range, progress: Any = None
) -> list[dict[str, Any]]:
    """One row per session: seed, solved, rollouts (at the stop), generations, best_f."""
    rows = []
    for s in seeds:
        res = LearningSession.create(world, replace(config, seed=int(s))).run()
        rows.append(
            {
                "seed": int(s),
                "solved": res.solved,
                "rollouts": res.rollouts,
                "generations": res.generations,
                "best_f": res.best_f,
                "stop_reason": res.stop_reason,
            }
        )
        if progress is not None:
            progress()
    return rows


def summarize(rows: list[dict[str, Any]], budget: int = 300) -> dict[str, Any]:
    """Solved fraction within ``budget`` rollouts, median rollouts of the solved sessions (and over
    all sessions, counting unsolved ones as the budget), and a 95 % Wilson interval."""
    n = len(rows)
    solved = [r["rollouts"] for r in rows if r["solved"] and r["rollouts"] <= budget]
    p = len(solved) / n if n else float("nan")
    lo, hi = wilson(len(solved), n)
    everyone = sorted([r["rollouts"] if r["solved"] else budget for r in rows])
    return {
        "sessions": n,
        "solved": len(solved),
        "solved_fraction": p,
        "solved_fraction_ci95": [lo, hi],
        "median_rollouts_solved": float(np.median(solved)) if solved else None,
        "median_rollouts_all": float(np.median(everyone)),
    }


def run_study(
    *,
    sessions: int,
    seed0: int = 0,
    surrogates: list[str],
    n_controls: int = 6,
    half_widths: list[float] | None = None,
    sigma_delay: float | None = None,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]:
    """Every (half-width, surrogate) setting over the seeds ``seed0 .. seed0 + sessions - 1``:
    (per-session rows, one summary a setting, the base geometry)."""
    from knitcap.learn.config import SessionConfig

    base = ToyGeometry.load()
    if sigma_delay is not None:
        base = replace(base, sigma_delay=float(sigma_delay))
    widths = half_widths or [base.half_width]
    summaries: list[dict[str, Any]] = []
    all_rows: list[dict[str, Any]] = []
    from rich.progress import Progress

    with Progress(disable=not progress) as bar:
        for h in widths:
            world = ToyWorld(replace(base, half_width=float(h)))
            for name in surrogates:
                cfg = SessionConfig.from_flat({"n_controls": n_controls, "surrogate": name})
                seeds = range(seed0, seed0 + sessions)
                t0 = time.perf_counter()
                job = bar.add_task(f"h={h:.3f} {name}", total=sessions)
                rows = run_sessions(world, cfg, seeds, progress=lambda j=job: bar.advance(j))
                summaries.append(
                    {
                        "half_width": h,
                        "sigma_delay": base.sigma_delay,
                        "surrogate": name,
                        "N": n_controls,
                        **summarize(rows),
                        "wall_seconds": time.perf_counter() - t0,
                    }
                )
                all_rows += [{"half_width": h, "surrogate": name, "N": n_controls, **r} for r in rows]
    return all_rows, summaries, base.to_dict()


def write_study(
    rows: list[dict[str, Any]], summaries: list[dict[str, Any]], geometry: dict[str, Any], out: Path
) -> None:
    """``<out>.csv`` (one row a session) and ``<out>.json`` (one summary a setting), atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(buf.getvalue().encode("utf-8"), out.with_suffix(".csv"))
    write_json_atomic(
        {"schema": "knitcap.learner-comparison/1", "geometry": geometry, "results": summaries},
        out.with_suffix(".json"),
    )


def markdown_table(summaries: list[dict[str, Any]]) -> str:
    """The summaries as a Markdown table (for docs/results)."""
    lines = [
        "| h (rad) | σ_delay (rad) | N | surrogate | sessions | solved | solved fraction (95 % CI) "
        "| median rollouts (solved) | median rollouts (all, unsolved = 300) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lo, hi = s["solved_fraction_ci95"]
        med = "-" if s["median_rollouts_solved"] is None else f"{s['median_rollouts_solved']:g}"
        lines.append(
            f"| {s['half_width']:g} | {s.get('sigma_delay', float('nan')):.4f} | {s['N']} | {s['surrogate']} "
            f"| {s['sessions']} | {s['solved']} "
            f"| {100 * s['solved_fraction']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f}) "
            f"| {med} | {s['median_rollouts_all']:g} |"
        )
    return "\n".join(lines)


def plot_solved_curves(rows: list[dict[str, Any]], out: str | Path, budget: int = 300) -> None:
    """Fig. 8-style curves: the fraction of sessions solved after a given number of rollouts, one
    curve a learner (rows as written to the CSV: surrogate, solved, rollouts)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    grid = np.arange(0, budget + 1)
    for name in dict.fromkeys(str(r["surrogate"]) for r in rows):
        mine = [r for r in rows if str(r["surrogate"]) == name]
        solved = np.array([int(r["rollouts"]) for r in mine if str(r["solved"]) == "True"])
        ax.plot(grid, [(solved <= g).sum() / len(mine) for g in grid], label=f"{name} ({len(mine)} sessions)")
    ax.set_xlabel("real rollouts")
    ax.set_ylabel("fraction of sessions solved")
    ax.set_xlim(0, budget)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    write_figure(fig, out, dpi=120)
