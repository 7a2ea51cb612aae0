"""A policy rolled out over seeded randomised trials: its success and perfect rates (issue 15, item 1).

Trial j has the rollout seed ``[study seed, 15, 2, j]`` (so the first 10 trials of a longer
evaluation are the paper's 10); every trial draws the world's conditions from that seed. With an
:class:`~knitcap.worlds.cloth.uncover.params.UncoverParams` each trial over-pulls the cap by
``overpull`` m and then does the eye-uncovering motion (success there: the cap still on the head
after the nod and at most ``threshold`` of the eyes covered).

    knitcap study cloth-evaluate --controls 0.9,0.8,0.7,0.7,0.8,0.9 --trials 60 --seed 1 --out DIR
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.studies import stats
from knitcap.studies.cloth.common import cached_world, jsonable, kind, trial_seed, world_key
from knitcap.studies.runner import ResultsCSV, run_tasks

EVALUATE_STREAM = 2
SCHEMA = "knitcap.cloth-evaluation/1"
COLUMNS = (
    "trial",
    "seed",
    "outcome",
    "theta_fail",
    "uncover_performed",
    "eye_coverage_before",
    "eye_coverage_after",
    "on_head_after_uncover",
    "uncover_success",
    "conditions",
)


def evaluation_trial_seeds(seed: int, trials: int) -> list[int]:
    """The rollout seeds of an evaluation's trials (module docstring)."""
    return [trial_seed(seed, EVALUATE_STREAM, j) for j in range(trials)]


def trial_row(
    world: Any, controls: Sequence[float], trial: int, seed: int, uncover: Any, overpull: float
) -> dict:
    """One trial: the rollout (and the uncovering motion when ``uncover`` is given)."""
    policy = Policy(np.asarray(controls, float))
    row: dict[str, Any] = {"trial": trial, "seed": seed}
    if uncover is None:
        o = world.rollout(policy, seed=seed)
        row.update(outcome=kind(o), theta_fail="" if o.theta_fail is None else repr(float(o.theta_fail)))
    else:
        from knitcap.worlds.cloth.uncover.run import uncover_eyes

        r = uncover_eyes(world, policy, uncover, seed, overpull=overpull)
        o = r.outcome
        row.update(
            outcome=kind(o),
            theta_fail="" if o.theta_fail is None else repr(float(o.theta_fail)),
            uncover_performed=int(r.performed),
            eye_coverage_before=repr(r.covered_before),
            eye_coverage_after=repr(r.covered_after),
            on_head_after_uncover=int(r.on_head_after),
            uncover_success=int(r.success),
        )
    row["conditions"] = json.dumps(o.details.get("conditions"), sort_keys=True)
    return row


def _task(task: tuple[str, list[float], list[tuple[int, int]], dict[str, Any] | None, float]) -> list[dict]:
    key, controls, trials, uncover, overpull = task
    world = cached_world(key)
    params = None
    if uncover is not None:
        from knitcap.worlds.cloth.uncover.params import UncoverParams

        params = UncoverParams().with_changes(**uncover)
    return [trial_row(world, controls, j, s, params, overpull) for j, s in trials]


def summarise_trials(rows: Sequence[dict[str, str]], threshold: float = 0.1) -> dict[str, Any]:
    """Success, perfect and (with the motion) uncovering rates with Wilson intervals; the motion's
    own rate is over the trials that *needed* it (the cap on the head with more than ``threshold``
    of the eyes covered)."""
    kinds = [r["outcome"] for r in rows]
    out: dict[str, Any] = {
        "trials": len(rows),
        "counts": {k: kinds.count(k) for k in ("perfect", "successful", "slip", "release")},
        "success": stats.rate([k in ("perfect", "successful") for k in kinds]),
        "perfect": stats.rate([k == "perfect" for k in kinds]),
    }
    if rows and rows[0].get("uncover_success", "") != "":
        performed = [r for r in rows if r["uncover_performed"] == "1"]
        needed = [r for r in performed if float(r["eye_coverage_before"]) > threshold]
        out["uncover"] = {
            "success_all_trials": stats.rate([r["uncover_success"] == "1" for r in rows]),
            "performed": len(performed),
            "needed": len(needed),
            "success_when_needed": stats.rate([r["uncover_success"] == "1" for r in needed]),
            "success_when_performed": stats.rate([r["uncover_success"] == "1" for r in performed]),
            "cap_on_after": stats.rate([r["on_head_after_uncover"] == "1" for r in performed]),
            "eyes_covered_before_mean": float(np.mean([float(r["eye_coverage_before"]) for r in performed]))
            if performed
            else None,
            "eyes_covered_after_mean": float(np.mean([float(r["eye_coverage_after"]) for r in performed]))
            if performed
            else None,
        }
    return out


def evaluate_policy(
    out: str | Path | None,
    world_params: dict[str, Any],
    controls: Sequence[float],
    *,
    trials: int,
    seed: int,
    uncover: dict[str, Any] | None = None,
    overpull: float = 0.0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    chunk: int = 5,
) -> dict[str, Any]:
    """Roll ``controls`` out ``trials`` times (module docstring); with ``out`` the rows go to
    ``out/trials.csv`` as they finish (resumable) and the summary to ``out/summary.json``."""
    if trials < 1:
        raise KnitcapError("--trials must be >= 1")
    controls = [float(x) for x in controls]
    threshold = 0.1
    if uncover is not None:
        from knitcap.worlds.cloth.uncover.params import UncoverParams

        threshold = UncoverParams().with_changes(**uncover).threshold
    key = world_key(world_params)
    pairs = list(enumerate(evaluation_trial_seeds(seed, trials)))
    collected: list[dict[str, Any]] = []
    table = None
    if out is not None:
        table = ResultsCSV(Path(out) / "trials.csv", COLUMNS, ("trial",))
        done = table.done()
        pairs = [(j, s) for j, s in pairs if (str(j),) not in done]
    tasks = [(key, controls, pairs[k : k + chunk], uncover, overpull) for k in range(0, len(pairs), chunk)]

    def keep(_t: Any, rows: list[dict[str, Any]]) -> None:
        if table is not None:
            table.append(rows)
        else:
            collected.extend(rows)

    t0 = time.perf_counter()
    run_tasks(
        _task,
        tasks,
        keep,
        workers=workers,
        scheduler=scheduler,
        progress="cloth evaluation (trials)" if progress else None,
        units=lambda t: len(t[2]),
    )
    if table is not None:
        rows = [r for r in table.rows() if int(r["trial"]) < trials]
    else:
        rows = [{k: ("" if r.get(k) is None else str(r[k])) for k in COLUMNS} for r in collected]
    rows.sort(key=lambda r: int(r["trial"]))
    summary = {
        "schema": SCHEMA,
        "controls": controls,
        "world_params": world_params,
        "seed": seed,
        "uncover": uncover,
        "overpull": overpull,
        **summarise_trials(rows, threshold),
        "first_10": summarise_trials(rows[:10], threshold),
        "wall_s": time.perf_counter() - t0,
        "rows": rows,
    }
    if out is not None:
        from knitcap.fileio import write_json_atomic

        write_json_atomic(jsonable(summary), Path(out) / "summary.json")
    return summary
