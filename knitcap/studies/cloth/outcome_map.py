"""The cloth world's outcome map: the probability of success against constant phi (issue 15, item 3).

For each configuration (a label and cloth-world parameters) and each constant azimuth phi, the path
phi(theta) = phi is rolled out ``trials`` times, trial i with the seed ``[study seed, 15, i]`` in
every configuration and at every phi (common random numbers: the same drawn conditions along a row
and across configurations, which makes differences between them paired). A row per rollout: the
outcome (perfect, successful, slip, release), theta_fail, the peak pinch force and the drawn
conditions. The summary per (configuration, phi): the success, perfect and slip rates with Wilson
intervals, and per configuration the *band*: the phi whose success rate is at least one half.

    knitcap study cloth-outcome-map --trials 20 --out docs/results/cloth-outcome-map
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic, write_figure, write_json_atomic
from knitcap.policy.spline import Policy
from knitcap.studies import stats
from knitcap.studies.cloth.common import cached_world, jsonable, kind, trial_seed, world_key
from knitcap.studies.runner import ResultsCSV, run_tasks

MAP_SCHEMA = "knitcap.cloth-outcome-map/2"
N_CONTROLS = 6
DEFAULT_PHIS = tuple(round(float(x), 2) for x in np.arange(0.4, 1.3001, 0.05))
COLUMNS = (
    "config",
    "phi",
    "trial",
    "seed",
    "outcome",
    "theta_fail",
    "peak_pinch_force",
    "steps",
    "cpu_s",
    "conditions",
)
KINDS = ("perfect", "successful", "slip", "release")


@dataclass(frozen=True)
class MapConfig:
    """One configuration of the map: a label and the cloth world's parameters (JSON values)."""

    label: str
    params: dict[str, Any] = field(default_factory=dict)


def _task(task: tuple[str, str, float, list[tuple[int, int]]]) -> list[dict[str, Any]]:
    """Roll out one constant path for a chunk of (trial, seed) pairs in one configuration."""
    label, key, phi, trials = task
    world = cached_world(key)
    rows = []
    for trial, seed in trials:
        c0 = time.process_time()
        o = world.rollout(Policy(np.full(N_CONTROLS, phi)), seed=seed)
        rows.append(
            {
                "config": label,
                "phi": repr(float(phi)),
                "trial": trial,
                "seed": seed,
                "outcome": kind(o),
                "theta_fail": "" if o.theta_fail is None else repr(float(o.theta_fail)),
                "peak_pinch_force": repr(float(o.details["peak_pinch_force"])),
                "steps": int(o.details["steps"]),
                "cpu_s": repr(time.process_time() - c0),
                "conditions": json.dumps(o.details.get("conditions"), sort_keys=True),
            }
        )
    return rows


def run_map(
    out: str | Path,
    configs: Sequence[MapConfig],
    *,
    phis: Sequence[float] = DEFAULT_PHIS,
    trials: int = 20,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    chunk: int = 5,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the map into ``out`` (``rows.csv``, appended as tasks finish: an interrupted run resumes
    where it stopped), then write the summary (``summary.json``, ``cloth-outcome-map.md``) and the
    figure (``cloth-outcome-map.png``); returns the summary."""
    if trials < 1:
        raise KnitcapError("--trials must be >= 1")
    labels = [c.label for c in configs]
    if len(set(labels)) != len(labels) or not labels:
        raise KnitcapError("the map's configurations need distinct labels")
    out = Path(out)
    table = ResultsCSV(out / "rows.csv", COLUMNS, ("config", "phi", "trial"))
    done = table.done()
    pairs = [(i, trial_seed(seed, i)) for i in range(trials)]
    tasks = []
    for cfg in configs:
        key = world_key(cfg.params)
        for phi in phis:
            pending = [(i, s) for i, s in pairs if (cfg.label, repr(float(phi)), str(i)) not in done]
            for k in range(0, len(pending), chunk):
                tasks.append((cfg.label, key, float(phi), pending[k : k + chunk]))
    t0 = time.perf_counter()
    run_tasks(
        _task,
        tasks,
        lambda _t, rows: table.append(rows),
        workers=workers,
        scheduler=scheduler,
        progress="cloth outcome map (rollouts)" if progress else None,
        units=lambda t: len(t[3]),
    )
    summary = summarise(table.rows(), configs, phis, trials)
    summary.update(seed=seed, trials=trials, wall_s_this_run=time.perf_counter() - t0)
    write_json_atomic(jsonable(summary), out / "summary.json")
    write_bytes_atomic(markdown(summary).encode(), out / "cloth-outcome-map.md")
    plot_map(summary, out / "cloth-outcome-map.png")
    if echo is not None:
        echo(markdown(summary))
    return summary


def summarise(
    rows: Sequence[dict[str, str]], configs: Sequence[MapConfig], phis: Sequence[float], trials: int
) -> dict[str, Any]:
    """Rates with Wilson intervals per (configuration, phi), and each configuration's band."""
    out: dict[str, Any] = {"schema": MAP_SCHEMA, "configs": [], "phis": [float(p) for p in phis]}
    for cfg in configs:
        cells = []
        for phi in phis:
            mine = [
                r
                for r in rows
                if r["config"] == cfg.label and float(r["phi"]) == float(phi) and int(r["trial"]) < trials
            ]
            kinds = [r["outcome"] for r in mine]
            cpu = [float(r["cpu_s"]) for r in mine]
            cells.append(
                {
                    "phi": float(phi),
                    "n": len(kinds),
                    "counts": {k: kinds.count(k) for k in KINDS},
                    "success": stats.rate([k in ("perfect", "successful") for k in kinds]),
                    "perfect": stats.rate([k == "perfect" for k in kinds]),
                    "slip": stats.rate([k == "slip" for k in kinds]),
                    "median_cpu_s": float(np.median(cpu)) if cpu else None,
                }
            )
        band = [c["phi"] for c in cells if c["n"] and c["success"]["rate"] >= 0.5]
        best = max(cells, key=lambda c: c["success"]["rate"] if c["n"] else -1.0)
        all_cpu = [float(r["cpu_s"]) for r in rows if r["config"] == cfg.label]
        out["configs"].append(
            {
                "label": cfg.label,
                "params": cfg.params,
                "cells": cells,
                "band": [min(band), max(band)] if band else None,
                "best_phi": best["phi"],
                "best_success": best["success"],
                "median_cpu_s": float(np.median(all_cpu)) if all_cpu else None,
            }
        )
    return out


def compare_maps(summary: dict[str, Any], a: str, b: str) -> dict[str, Any]:
    """Whether configuration ``b`` reproduces ``a``'s map: band edges within one phi step, and at
    each phi the two success rates' Wilson intervals overlapping (the issue's check of a speed-up)."""
    by = {c["label"]: c for c in summary["configs"]}
    if a not in by or b not in by:
        raise KnitcapError(f"the summary has no configuration {a!r} or {b!r}")
    ca, cb = by[a], by[b]
    phis = summary["phis"]
    step = min(np.diff(phis)) if len(phis) > 1 else 0.0
    edges = None
    if ca["band"] and cb["band"]:
        edges = [abs(x - y) for x, y in zip(ca["band"], cb["band"], strict=True)]
    disjoint = []
    for x, y in zip(ca["cells"], cb["cells"], strict=True):
        (lo1, hi1), (lo2, hi2) = x["success"]["ci95"], y["success"]["ci95"]
        if hi1 < lo2 or hi2 < lo1:
            disjoint.append(x["phi"])
    return {
        "a": a,
        "b": b,
        "band_a": ca["band"],
        "band_b": cb["band"],
        "edge_shift": edges,
        "edges_within_one_step": edges is not None and all(e <= step + 1e-9 for e in edges),
        "phis_with_disjoint_intervals": disjoint,
        "median_cpu_s": [ca["median_cpu_s"], cb["median_cpu_s"]],
    }


def markdown(summary: dict[str, Any]) -> str:
    """The map as a Markdown table: success rate (perfect rate) with intervals, per phi."""
    lines = []
    for c in summary["configs"]:
        lines += [
            f"**{c['label']}** (parameters {json.dumps(c['params'], sort_keys=True)}): band (success >= 0.5) "
            f"{c['band']}, median CPU {c['median_cpu_s']:.3f} s a rollout",
            "",
            "| phi | n | success [95 % CI] | perfect | slip | release |",
            "|---|---|---|---|---|---|",
        ]
        for cell in c["cells"]:
            s = cell["success"]
            lines.append(
                f"| {cell['phi']:.2f} | {cell['n']} | {s['rate']:.2f} "
                f"[{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] | "
                f"{cell['counts']['perfect']} | {cell['counts']['slip']} | {cell['counts']['release']} |"
            )
        lines.append("")
    return "\n".join(lines)


def plot_map(summary: dict[str, Any], path: str | Path) -> Path:
    """Success probability against constant phi, one line per configuration with Wilson bars, and
    the share of each outcome for the last configuration (the current world, when a map compares
    an old setting with it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True, gridspec_kw={"height_ratios": [1.3, 1]})
    ax = axes[0]
    for i, c in enumerate(summary["configs"]):
        phi = np.array([x["phi"] for x in c["cells"]]) + 0.006 * (i - (len(summary["configs"]) - 1) / 2)
        p = np.array([x["success"]["rate"] for x in c["cells"]])
        lo = np.array([x["success"]["ci95"][0] for x in c["cells"]])
        hi = np.array([x["success"]["ci95"][1] for x in c["cells"]])
        ax.errorbar(phi, p, yerr=[p - lo, hi - p], marker="o", ms=4, capsize=2, label=c["label"])
    ax.axhline(0.5, color="0.6", lw=0.8, ls=":")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("P(success) (95 % Wilson)")
    ax.set_title("Cloth world: success against constant phi, under the robot's variability")
    ax.legend(fontsize=8)
    c = summary["configs"][-1]
    phi = np.array([x["phi"] for x in c["cells"]])
    n = np.array([max(1, x["n"]) for x in c["cells"]])
    bottom = np.zeros(len(phi))
    colors = {"slip": "#d62728", "successful": "#2ca02c", "perfect": "#1f77b4", "release": "#ff7f0e"}
    for k in ("slip", "perfect", "successful", "release"):
        share = np.array([x["counts"][k] for x in c["cells"]]) / n
        axes[1].bar(phi, share, width=0.04, bottom=bottom, color=colors[k], label=k)
        bottom += share
    axes[1].set_xlabel("constant phi (rad)")
    axes[1].set_ylabel(f"share of outcomes ({c['label']})")
    axes[1].legend(fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    fig.tight_layout()
    return write_figure(fig, path, dpi=110)
