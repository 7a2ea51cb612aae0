"""The cloth learners study's table and figures (:mod:`knitcap.studies.cloth.learners`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.fileio import write_figure


def _ci(lo: float, hi: float, digits: int = 0) -> str:
    def f(x: float) -> str:
        return "never" if math.isinf(x) else f"{x:.{digits}f}"

    return f"[{f(lo)}, {f(hi)}]"


def markdown(summary: dict[str, Any]) -> str:
    """The table of the learners (one row each) and the paired tests."""
    lines = [
        f"{summary.get('sessions')} sessions per learner, at most {summary.get('max_rollouts')} rollouts "
        "each, "
        f"the final policy rolled out {summary.get('trials')} times (seeded, randomised); world parameters "
        f"{summary.get('world_params')}, study seed {summary.get('seed')}.",
        "",
        "| learner | sessions | stop rule reached [95 % CI] | rollouts to the stop rule, median [95 % CI] | "
        "final success rate, pooled [95 % CI] | final perfect rate, pooled | mean final success rate "
        "(SD) | stopped with a final success rate < 0.5 | successes in generation 1, mean |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary["learners"].items():
        r = s["reached_stop_rule"]
        fs, fp = s["final_success_pooled"], s["final_perfect_pooled"]
        med = "never" if math.isinf(s["rollouts_median"]) else f"{s['rollouts_median']:.0f}"
        sd = "" if s["final_success_sd"] is None else f" ({s['final_success_sd']:.2f})"
        mean = "" if s["final_success_mean"] is None else f"{s['final_success_mean']:.3f}{sd}"
        first = s["first_generation_successes_mean"]
        poor = s["poor_policy_at_stop"]
        lines.append(
            f"| {name} | {s['sessions']} | {r['k']}/{r['n']} = {r['rate']:.2f} "
            f"[{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] | {med} {_ci(*s['rollouts_ci95'])} | "
            f"{fs['k']}/{fs['n']} = {fs['rate']:.3f} [{fs['ci95'][0]:.3f}, {fs['ci95'][1]:.3f}] | "
            f"{fp['rate']:.3f} [{fp['ci95'][0]:.3f}, {fp['ci95'][1]:.3f}] | {mean} | "
            f"{poor['k']}/{poor['n']} | {'' if first is None else f'{first:.2f}'} |"
        )
    lines += [
        "",
        "Paired tests (session i of every learner has the same seed: the same start and the same drawn "
        "conditions): Wilcoxon signed-rank on the rollouts to the stop rule (sessions that did not reach "
        "it at max-rollouts + 1), exact sign test on reaching it, Wilcoxon on the final success rates.",
        "",
        "| a | b | pairs | rollouts: median a - b, p | reached: a only / b only, p "
        "| final success: median a - b, p |",
        "|---|---|---|---|---|---|",
    ]
    for t in summary["paired_tests"]:
        r, s, f = t["rollouts_rank_test"], t["reached_sign_test"], t["final_success_rank_test"]
        lines.append(
            f"| {t['a']} | {t['b']} | {t['pairs']} | {r['median_difference']:+.1f}, p = {r['p_value']:.3g} | "
            f"{s['a_only']} / {s['b_only']}, p = {s['p_value']:.3g} | "
            f"{f['median_difference']:+.3f}, p = {f['p_value']:.3g} |"
        )
    return "\n".join(lines) + "\n"


def plot_learners(
    rows: Sequence[dict[str, str]], learners: Sequence[str], max_rollouts: int, path: str | Path
) -> Path:
    """(a) rollouts to the stop rule per learner (sessions that did not reach it drawn at the
    budget, hollow), (b) the final policy's success rate per learner (each session a dot, the mean
    with its 95 % interval)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)  # the horizontal jitter of the dots only
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, name in enumerate(learners):
        mine = [r for r in rows if r["learner"] == name]
        if not mine:
            continue
        reached = np.array([r["reached_stop_rule"] == "1" for r in mine])
        rollouts = np.array([float(r["rollouts"]) for r in mine])
        rates = np.array([float(r["success_rate"]) for r in mine])
        x = i + rng.uniform(-0.18, 0.18, len(mine))
        ax = axes[0]
        ax.boxplot(rollouts[reached], positions=[i], widths=0.5, showfliers=False) if reached.any() else None
        ax.scatter(x[reached], rollouts[reached], s=9, alpha=0.6, color=f"C{i}")
        ax.scatter(
            x[~reached], np.full((~reached).sum(), max_rollouts), s=14, facecolors="none", edgecolors=f"C{i}"
        )
        ax = axes[1]
        ax.scatter(x, rates, s=9, alpha=0.5, color=f"C{i}")
        m = rates.mean()
        half = 1.96 * rates.std(ddof=1) / math.sqrt(len(rates)) if len(rates) > 1 else 0.0
        ax.errorbar([i + 0.32], [m], yerr=[[half], [half]], fmt="D", color="k", capsize=4)
    for ax in axes:
        ax.set_xticks(range(len(learners)), list(learners))
    axes[0].set_ylabel("rollouts to the stop rule (hollow: not reached)")
    axes[0].set_title("(a) rollouts until more than half of a generation succeeds")
    axes[1].set_ylabel("success rate of the final policy")
    axes[1].set_ylim(-0.03, 1.03)
    axes[1].set_title("(b) the final policy over seeded randomised trials")
    fig.tight_layout()
    return write_figure(fig, path, dpi=110)
