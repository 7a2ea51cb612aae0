"""Learned policies replayed on other heads without relearning (issue 15, item 1: transfer as rates).

The policy lives in head-centric coordinates (eq. 2), so the trajectory is rebuilt on each head's own
(perceived) ellipsoid. Each of the given policies is rolled out ``trials`` times on each head, trial j
of policy k with the seed ``[study seed, 15, 5, k, j]`` on every head (paired across heads), under
the world's variability. Rates with Wilson intervals per head, pooled over the policies and per
policy.

    knitcap study cloth-transfer --policies docs/results/learners-cloth/sessions.csv --out DIR
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.studies import stats
from knitcap.studies.cloth.common import cached_world, jsonable, kind, trial_seed, world_key
from knitcap.studies.runner import ResultsCSV, run_tasks

TRANSFER_STREAM = 5
SCHEMA = "knitcap.cloth-transfer/1"
COLUMNS = ("head", "policy", "trial", "seed", "outcome", "theta_fail")


def transfer_heads() -> dict[str, dict[str, Any]]:
    """The heads of the transfer test as world parameters: the default, 10 % smaller and larger,
    and the procedural mannequin (another shape: a face, ears, a nape)."""
    from knitcap.head.mannequin import mannequin_head_model
    from knitcap.worlds.cloth.heads import default_head

    return {
        "default": {},
        "smaller (-10 %)": {"head": default_head(0.9).to_dict()},
        "larger (+10 %)": {"head": default_head(1.1).to_dict()},
        "mannequin (other shape)": {"head": mannequin_head_model(1.0).to_dict(), "shape": "mannequin"},
    }


def _task(task: tuple[str, str, int, list[float], list[tuple[int, int]]]) -> list[dict[str, Any]]:
    head, key, k, controls, trials = task
    world = cached_world(key)
    policy = Policy(np.asarray(controls, float))
    rows = []
    for j, s in trials:
        o = world.rollout(policy, seed=s)
        rows.append(
            {
                "head": head,
                "policy": k,
                "trial": j,
                "seed": s,
                "outcome": kind(o),
                "theta_fail": "" if o.theta_fail is None else repr(float(o.theta_fail)),
            }
        )
    return rows


def run_transfer(
    out: str | Path,
    policies: Sequence[Sequence[float]],
    base_params: dict[str, Any],
    *,
    heads: dict[str, dict[str, Any]] | None = None,
    trials: int = 20,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every (head, policy, trial) not yet in ``out/trials.csv``; then ``summary.json`` and
    ``cloth-transfer.md``."""
    if not policies or trials < 1:
        raise KnitcapError("the transfer study needs policies and at least one trial")
    heads = transfer_heads() if heads is None else heads
    out = Path(out)
    table = ResultsCSV(out / "trials.csv", COLUMNS, ("head", "policy", "trial"))
    done = table.done()
    tasks = []
    for head, extra in heads.items():
        key = world_key({**base_params, **extra})
        for k, controls in enumerate(policies):
            pending = [
                (j, trial_seed(seed, TRANSFER_STREAM, k, j))
                for j in range(trials)
                if (head, str(k), str(j)) not in done
            ]
            for c in range(0, len(pending), 5):
                tasks.append((head, key, k, [float(x) for x in controls], pending[c : c + 5]))
    t0 = time.perf_counter()
    run_tasks(
        _task,
        tasks,
        lambda _t, rows: table.append(rows),
        workers=workers,
        scheduler=scheduler,
        progress="cloth transfer (rollouts)" if progress else None,
        units=lambda t: len(t[4]),
    )
    rows = table.rows()
    summary: dict[str, Any] = {"schema": SCHEMA, "seed": seed, "trials": trials, "heads": {}, "policies": []}
    summary["policies"] = [[float(x) for x in p] for p in policies]
    for head in heads:
        mine = [
            r
            for r in rows
            if r["head"] == head and int(r["policy"]) < len(policies) and int(r["trial"]) < trials
        ]
        kinds = [r["outcome"] for r in mine]
        summary["heads"][head] = {
            "params": {k: v for k, v in heads[head].items() if k != "head"},
            "counts": {k: kinds.count(k) for k in ("perfect", "successful", "slip", "release")},
            "success": stats.rate([k in ("perfect", "successful") for k in kinds]),
            "per_policy": [
                stats.rate(
                    [r["outcome"] in ("perfect", "successful") for r in mine if int(r["policy"]) == k]
                )["rate"]
                for k in range(len(policies))
            ],
        }
    summary["wall_s_this_run"] = time.perf_counter() - t0
    from knitcap.fileio import write_bytes_atomic, write_json_atomic

    write_json_atomic(jsonable(summary), out / "summary.json")
    write_bytes_atomic(markdown(summary).encode(), out / "cloth-transfer.md")
    if echo is not None:
        echo(markdown(summary))
    return summary


def markdown(summary: dict[str, Any]) -> str:
    """The transfer table."""
    n = len(summary["policies"])
    lines = [
        f"{n} learned policies, {summary['trials']} seeded randomised trials each on every head.",
        "",
        "| head | perfect | successful | slip | release | success rate [95 % CI] | per policy |",
        "|---|---|---|---|---|---|---|",
    ]
    for head, h in summary["heads"].items():
        c, s = h["counts"], h["success"]
        per = ", ".join(f"{x:.2f}" for x in h["per_policy"])
        lines.append(
            f"| {head} | {c['perfect']} | {c['successful']} | {c['slip']} | {c['release']} | "
            f"{s['k']}/{s['n']} = {s['rate']:.2f} [{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] | {per} |"
        )
    return "\n".join(lines) + "\n"
