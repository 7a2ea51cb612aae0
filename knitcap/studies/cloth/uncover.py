"""The eye-uncovering pull, chosen by a search in simulation and evaluated after learned policies
(issue 15, item 2; paper §VIII: "a line whose angle and length have been derived empirically").

A candidate trial: one of the learned policies is rolled out with the cap over-pulled ``overpull``
m down the face (the robot's habit that §VIII reports; the simulated cap does not cover the eyes by
itself), the world's conditions drawn from the trial's seed. The trial *needs* the motion when the
cap is then on the head and covers more than ``threshold`` (0.1) of the eyes; only those trials
count (on the others the motion has nothing to do, or the cap is already off: their share is
reported too). The motion grasps the cap on the *perceived* head's symmetry plane and pulls it back;
success: the cap still on the head after the nod and at most ``threshold`` of the eyes covered.

1. **Search**: candidate trials (seeds ``[study seed, 15, 3, j]``, the policies in turn) are rolled
   out in rounds until ``search_trials`` of them need the motion (the first ones in trial order, so
   the set does not depend on the number of workers); from each such trial's state every (angle,
   length, speed) of the grid is tried (the same start states for every pull: a paired
   comparison). The pull with the highest success rate wins (ties: the first in the grid's order,
   angles, then lengths, then speeds as given).
2. **Evaluation**: after each policy, new candidate trials (seeds ``[study seed, 15, 4, k, j]``)
   until ``eval_trials`` need the motion; the winner's success rate with its Wilson interval per
   policy and pooled.

    knitcap study cloth-uncover --policies docs/results/learners-cloth/sessions.csv --out DIR
"""

from __future__ import annotations

import csv
import itertools
import json
import math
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

SEARCH_STREAM, EVAL_STREAM = 3, 4
SCHEMA = "knitcap.cloth-uncover-study/1"
DEFAULT_ANGLES = (0.0, math.radians(20.0), math.radians(40.0))
DEFAULT_LENGTHS = (0.04, 0.06, 0.08)
DEFAULT_SPEEDS = (0.05, 0.1, 0.2)
SEARCH_COLUMNS = (
    "trial",
    "seed",
    "policy",
    "pull",
    "angle",
    "length",
    "speed",
    "outcome",
    "needed",
    "performed",
    "covered_before",
    "covered_after",
    "on_head_after",
    "success",
)
EVAL_COLUMNS = (
    "policy",
    "trial",
    "seed",
    "outcome",
    "needed",
    "performed",
    "covered_before",
    "covered_after",
    "on_head_after",
    "success",
)


def policies_from_csv(
    path: str | Path, count: int, learner: str = "paper", min_success: float = 0.5
) -> list[list[float]]:
    """The final controls of the first ``count`` sessions of ``learner`` (in session order) that
    reached the stop rule with a final success rate of at least ``min_success`` (a policy a robot
    would go on with), from a ``knitcap study cloth-learners`` sessions.csv."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise KnitcapError(f"cannot read {path}: {exc.strerror or exc}") from None
    mine = sorted(
        (
            r
            for r in rows
            if r.get("learner") == learner
            and r.get("reached_stop_rule") == "1"
            and float(r.get("success_rate") or 0.0) >= min_success
        ),
        key=lambda r: int(r["session"]),
    )
    if len(mine) < count:
        raise KnitcapError(
            f"{path} has {len(mine)} {learner} sessions that reached the stop rule; {count} needed"
        )
    return [[float(x) for x in json.loads(r["final_controls"])] for r in mine[:count]]


def pull_grid(
    angles: Sequence[float], lengths: Sequence[float], speeds: Sequence[float]
) -> list[dict[str, float]]:
    """Every (angle, length, speed), angles outermost."""
    return [
        {"angle": float(a), "length": float(b), "speed": float(c)}
        for a, b, c in itertools.product(angles, lengths, speeds)
    ]


def _motions(
    world: Any,
    controls: Sequence[float],
    seed: int,
    pulls: Sequence[dict[str, float]],
    overpull: float,
    base: dict[str, Any],
) -> tuple[str, float | None, list[Any]]:
    """Roll out (over-pulled); when the trial needs the motion, try every pull from the same final
    state. Returns the rollout's kind, the eye coverage before (None after a slip) and the results
    (None where no motion ran)."""
    from knitcap.worlds.cloth.uncover.eyes import eye_coverage
    from knitcap.worlds.cloth.uncover.overpull import overpull_trajectory
    from knitcap.worlds.cloth.uncover.params import UncoverParams
    from knitcap.worlds.cloth.uncover.run import uncover_from_state
    from knitcap.worlds.cloth.variability import NOMINAL

    policy = Policy(np.asarray(controls, float))
    sim, traj, cond = world.prepare(policy, seed)
    frame = cond.perceived(world.policy_head.ellipsoid)
    if overpull > 0:
        traj = overpull_trajectory(traj, frame, depth=overpull)
    outcome = world.run(sim, traj, policy.phi_mean(), cond, seed)
    label = kind(outcome)
    if label not in ("perfect", "successful"):
        return label, None, [None] * len(pulls)
    first = UncoverParams().with_changes(**base)
    covered = eye_coverage(sim, first)
    if covered <= first.threshold:
        return label, covered, [None] * len(pulls)
    results = []
    sim.apply(cond)
    try:
        for p in pulls:
            params = UncoverParams().with_changes(**{**base, **p})
            results.append(uncover_from_state(sim, params, grasp_ellipsoid=frame))
    finally:
        sim.apply(NOMINAL)
    return label, covered, results


def _row(covered: float | None, res: Any) -> dict[str, Any]:
    out: dict[str, Any] = {
        "needed": int(res is not None),
        "covered_before": "" if covered is None else repr(covered),
    }
    if res is None:
        return out | {"performed": 0, "covered_after": "", "on_head_after": 0, "success": 0}
    return out | {
        "performed": int(res.performed),
        "covered_after": repr(res.covered_after),
        "on_head_after": int(res.on_head_after),
        "success": int(res.success),
    }


def _search_task(task: tuple) -> list[dict[str, Any]]:
    key, j, seed, k, controls, pulls, overpull, base = task
    world = cached_world(key)
    label, covered, results = _motions(world, controls, seed, pulls, overpull, base)
    return [
        {"trial": j, "seed": seed, "policy": k, "pull": i, **p, "outcome": label, **_row(covered, r)}
        for i, (p, r) in enumerate(zip(pulls, results, strict=True))
    ]


def _eval_task(task: tuple) -> list[dict[str, Any]]:
    key, k, j, seed, controls, pull, overpull, base = task
    world = cached_world(key)
    label, covered, results = _motions(world, controls, seed, [pull], overpull, base)
    return [{"policy": k, "trial": j, "seed": seed, "outcome": label, **_row(covered, results[0])}]


def _in_rounds(
    table: ResultsCSV,
    make: Callable[[int], tuple],
    key_of: Callable[[dict[str, str]], tuple[int, ...]],
    groups: Sequence[int],
    wanted: int,
    attempts: int,
    fn: Callable[[tuple], list[dict[str, Any]]],
    units: int,
    label: str | None,
    workers: int,
    scheduler: str | None,
) -> dict[int, list[int]]:
    """Run candidate trials (``make(group, j)`` for each group) in rounds until each group has
    ``wanted`` trials that needed the motion or ``attempts`` candidates; returns each group's first
    ``wanted`` needed trials (in trial order)."""
    chosen: dict[int, list[int]] = {}
    for _ in range(attempts):
        rows = table.rows()
        tried: dict[int, set[int]] = {g: set() for g in groups}
        needed: dict[int, set[int]] = {g: set() for g in groups}
        count: dict[tuple[int, int], int] = {}
        for r in rows:
            g, j = key_of(r)
            if g in tried:
                count[(g, j)] = count.get((g, j), 0) + 1
                if count[(g, j)] == units:
                    tried[g].add(j)
                    if r["needed"] == "1":
                        needed[g].add(j)
        tasks = []
        for g in groups:
            have = sorted(needed[g])
            if len(have) >= wanted:
                chosen[g] = have[:wanted]
                continue
            # the next candidates: enough for the missing trials at the rate seen so far (at least 4)
            rate = len(needed[g]) / len(tried[g]) if tried[g] else 0.5
            more = max(4, int(np.ceil((wanted - len(have)) / max(rate, 0.1))))
            pending = [j for j in range(attempts) if j not in tried[g]][:more]
            if not pending:
                chosen[g] = have
                continue
            tasks += [make(g, j) for j in pending]
        if not tasks:
            break
        run_tasks(fn, tasks, lambda _t, rows: table.append(rows), workers=workers, scheduler=scheduler,
                  progress=label)  # fmt: skip
    return chosen


def run_uncover_study(
    out: str | Path,
    policies: Sequence[Sequence[float]],
    world_params: dict[str, Any],
    *,
    pulls: Sequence[dict[str, float]],
    search_trials: int = 20,
    eval_trials: int = 20,
    attempts: int = 200,
    overpull: float = 0.05,
    base: dict[str, Any] | None = None,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """The search, then the evaluation (module docstring), each trying at most ``attempts``
    candidate trials (per policy in the evaluation); both CSVs resumable; writes ``summary.json``
    and ``eye-uncovering-study.md`` under ``out``."""
    if not policies or search_trials < 1 or eval_trials < 1 or not pulls or attempts < 1:
        raise KnitcapError("the uncovering study needs policies, pulls and at least one trial of each phase")
    out = Path(out)
    base = dict(base or {})
    key = world_key(world_params)
    policies = [[float(x) for x in p] for p in policies]
    pulls = list(pulls)
    t0 = time.perf_counter()
    search = ResultsCSV(out / "search.csv", SEARCH_COLUMNS, ("trial", "pull"))

    def search_task(_g: int, j: int) -> tuple:
        k = j % len(policies)
        return (key, j, trial_seed(seed, SEARCH_STREAM, j), k, policies[k], pulls, overpull, base)

    used = _in_rounds(
        search, search_task, lambda r: (0, int(r["trial"])), [0], search_trials, attempts, _search_task,
        len(pulls), "uncover search (candidate trials)" if progress else None, workers, scheduler,
    )[0]  # fmt: skip
    all_search = search.rows()
    srows = [r for r in all_search if int(r["trial"]) in set(used)]
    grid = []
    for i, p in enumerate(pulls):
        mine = [r for r in srows if int(r["pull"]) == i]
        grid.append({**p, "pull": i, "success": stats.rate([r["success"] == "1" for r in mine])})
    best = max(grid, key=lambda g: (g["success"]["rate"], -g["pull"]))
    chosen = {k: best[k] for k in ("angle", "length", "speed")}
    evaluation = ResultsCSV(out / "evaluation.csv", EVAL_COLUMNS, ("policy", "trial"))

    def eval_task(k: int, j: int) -> tuple:
        return (key, k, j, trial_seed(seed, EVAL_STREAM, k, j), policies[k], chosen, overpull, base)

    picked = _in_rounds(
        evaluation, eval_task, lambda r: (int(r["policy"]), int(r["trial"])), range(len(policies)),
        eval_trials, attempts, _eval_task, 1, "uncover evaluation (candidate trials)" if progress else None,
        workers, scheduler,
    )  # fmt: skip
    erows_all = evaluation.rows()
    per_policy = []
    erows = []
    for k in range(len(policies)):
        tried = [r for r in erows_all if int(r["policy"]) == k]
        last = max(picked.get(k, []), default=-1)
        upto = [r for r in tried if int(r["trial"]) <= last]  # the candidates drawn up to the last used
        mine = [r for r in tried if int(r["trial"]) in set(picked.get(k, []))]
        erows += mine
        per_policy.append(_rates(mine, upto) | {"policy": k, "controls": policies[k]})
    last_used = {p: max(picked.get(p, []), default=-1) for p in range(len(policies))}
    upto_all = [r for r in erows_all if int(r["trial"]) <= last_used.get(int(r["policy"]), -1)]
    search_upto = [r for r in all_search if int(r["pull"]) == 0 and int(r["trial"]) <= max(used, default=-1)]
    summary = {
        "schema": SCHEMA,
        "seed": seed,
        "world_params": world_params,
        "overpull": overpull,
        "base": base,
        "search_trials": search_trials,
        "search_used": used,
        "search_candidates": _candidates(search_upto),
        "eval_trials": eval_trials,
        "grid": grid,
        "chosen": chosen,
        "policies": per_policy,
        "pooled": _rates(erows, upto_all),
        "wall_s_this_run": time.perf_counter() - t0,
    }
    from knitcap.fileio import write_bytes_atomic, write_json_atomic

    write_json_atomic(jsonable(summary), out / "summary.json")
    write_bytes_atomic(markdown(summary).encode(), out / "eye-uncovering-study.md")
    if echo is not None:
        echo(markdown(summary))
    return summary


def _candidates(rows: Sequence[dict[str, str]]) -> dict[str, Any]:
    """What became of the candidate trials: the rollout's outcome, and whether the motion was needed."""
    kinds = [r["outcome"] for r in rows]
    return {
        "trials": len(rows),
        "counts": {k: kinds.count(k) for k in ("perfect", "successful", "slip", "release")},
        "needed": stats.rate([r["needed"] == "1" for r in rows]),
        "cap_on": stats.rate([k in ("perfect", "successful") for k in kinds]),
    }


def _rates(rows: Sequence[dict[str, str]], candidates: Sequence[dict[str, str]] = ()) -> dict[str, Any]:
    """The motion's success over the trials that needed it (``rows``), and what became of all the
    candidate trials drawn meanwhile."""
    performed = [r for r in rows if r["performed"] == "1"]
    return {
        "trials": len(rows),
        "success": stats.rate([r["success"] == "1" for r in rows]),
        "cap_on_after": stats.rate([r["on_head_after"] == "1" for r in performed]),
        "eyes_uncovered": stats.rate(
            [r["covered_after"] != "" and float(r["covered_after"]) <= 0.1 for r in performed]
        ),
        "covered_before_mean": float(np.mean([float(r["covered_before"]) for r in rows])) if rows else None,
        "candidates": _candidates(candidates),
    }


def _fmt(r: dict[str, Any]) -> str:
    lo, hi = r["ci95"]
    return f"{r['k']}/{r['n']} = {r['rate']:.2f} [{lo:.2f}, {hi:.2f}]"


def markdown(summary: dict[str, Any]) -> str:
    """The search grid and the evaluation as Markdown tables."""
    sc = summary["search_candidates"]
    lines = [
        f"Search: {len(summary['search_used'])} trials that needed the motion (the cap on the head, more "
        f"than 0.1 of the eyes covered after the {summary['overpull']} m over-pull), out of {sc['trials']} "
        f"candidate trials ({sc['needed']['k']} needed it; the cap was on in {sc['cap_on']['k']}); every "
        "pull from the same states; success = the cap on after the nod and eye coverage <= 0.1:",
        "",
        "| angle (deg) | length (cm) | speed (m/s) | success [95 % CI] |",
        "|---|---|---|---|",
    ]
    for g in summary["grid"]:
        deg, cm = math.degrees(g["angle"]), 100 * g["length"]
        lines.append(f"| {deg:.0f} | {cm:.0f} | {g['speed']:.2f} | {_fmt(g['success'])} |")
    c = summary["chosen"]
    lines += [
        "",
        f"Chosen: angle {c['angle']!r} rad ({math.degrees(c['angle']):.1f} deg), length {c['length']!r} m, "
        f"speed {c['speed']!r} m/s.",
        "",
        f"Evaluation: new trials after each of {len(summary['policies'])} learned policies, until "
        f"{summary['eval_trials']} needed the motion.",
        "",
        "| policy | success [95 % CI] | cap on after | eyes uncovered | eyes covered before, mean "
        "| candidate trials: cap on / needed / drawn |",
        "|---|---|---|---|---|---|",
    ]
    for p in [*summary["policies"], {"policy": "all", **summary["pooled"]}]:
        cov = p["covered_before_mean"]
        cand = p["candidates"]
        lines.append(
            f"| {p['policy']} | {_fmt(p['success'])} | {_fmt(p['cap_on_after'])} | "
            f"{_fmt(p['eyes_uncovered'])} | "
            f"{'' if cov is None else f'{cov:.2f}'} | {cand['cap_on']['k']} / {cand['needed']['k']} / "
            f"{cand['trials']} |"
        )
    return "\n".join(lines) + "\n"
