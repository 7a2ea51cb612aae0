"""Learners compared in the cloth world (issue 15, item 4): many sessions each, paired, on a cluster.

Every session learns in the cloth world (by default under the robot's variability) with the paper's
settings (N = 6, lambda = 9, sigma0 = pi/8, c_contact = 0.1, a random high start in [1.0, 1.5]) and
the robot's stop rule (more than half of a generation successful or perfect) within
``max_rollouts``; only the learner differs:

* ``paper``: Active-CMA-ES with kNN preselection (lambda_pre = 60, k = 2), the default
  :class:`~knitcap.learn.config.SessionConfig`;
* ``none``: plain Active-CMA-ES;
* ``failure-structure``: the failure-structure learner of :mod:`knitcap.learn`.

Session i has the seed ``study_session_seed(study seed, i)`` for every learner, so its initial mean
and its rollouts' seeds (and so their drawn conditions) are the same for all learners: the
comparison is paired. The final policy (the optimizer's mean at the stop) is then rolled out
``trials`` times with the seeds ``[session seed, 7, 0, j]`` (the same trials for every learner).
A CSV row per session: learner, session, seed, rollouts to the stop rule, whether it was reached,
and the final policy's success and perfect rates.

    knitcap study cloth-learners --learners paper,none,failure-structure --sessions 100 \\
        --max-rollouts 72 --workers 2 --out docs/results/learners-cloth
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knitcap import seeds
from knitcap.errors import KnitcapError
from knitcap.studies import stats
from knitcap.studies.cloth.common import cached_world, evaluate, evaluation_seeds, jsonable, world_key
from knitcap.studies.runner import ResultsCSV, run_tasks

LEARNERS: dict[str, dict[str, Any]] = {
    "paper": {},
    "none": {"surrogate": "none"},
    "failure-structure": {"surrogate": "failure-structure"},
}
"""A learner's name to its changes of the default (the paper's) session configuration."""
COLUMNS = (
    "learner",
    "session",
    "seed",
    "rollouts",
    "reached_stop_rule",
    "stop_reason",
    "generations",
    "successes_first_generation",
    "trials",
    "successes",
    "perfects",
    "success_rate",
    "perfect_rate",
    "final_controls",
    "cpu_s",
)
SCHEMA = "knitcap.cloth-learners/1"


def parse_learners(text: str) -> list[str]:
    """``paper,none,failure-structure`` to a list (a one-line error for an unknown learner)."""
    names = [x.strip() for x in text.split(",") if x.strip()]
    unknown = [n for n in names if n not in LEARNERS]
    if not names or unknown:
        raise KnitcapError(
            f"--learners must be a comma-separated list of {', '.join(LEARNERS)}, got {text!r}"
        )
    if len(set(names)) != len(names):
        raise KnitcapError(f"--learners names a learner twice: {text!r}")
    return names


def session_config(learner: str, seed: int, max_rollouts: int) -> Any:
    """The session configuration of ``learner`` (module docstring)."""
    from knitcap.learn.config import SessionConfig

    flat = {"seed": seed, "max_rollouts": max_rollouts, "stop_rule": "majority", **LEARNERS[learner]}
    return SessionConfig().replace(**flat)


def run_session(task: tuple[str, int, int, int, str, int]) -> dict[str, Any]:
    """One session and the evaluation of its final policy (a worker's task)."""
    from knitcap.learn.session import LearningSession

    learner, index, seed, max_rollouts, key, trials = task
    world = cached_world(key)
    c0 = time.process_time()
    result = LearningSession.create(world, session_config(learner, seed, max_rollouts)).run()
    first = result.history[0] if result.history else {}
    told = [f for f in (first.get("told_f") or []) if f is not None]
    ev = evaluate(world, result.mean, evaluation_seeds(seed, trials))
    return {
        "learner": learner,
        "session": index,
        "seed": seed,
        "rollouts": result.rollouts,
        "reached_stop_rule": int(bool(result.solved)),
        "stop_reason": result.stop_reason or "",
        "generations": result.generations,
        "successes_first_generation": sum(f <= -10.0 for f in told),
        "trials": trials,
        "successes": ev["success"]["k"],
        "perfects": ev["perfect"]["k"],
        "success_rate": repr(ev["success"]["rate"]),
        "perfect_rate": repr(ev["perfect"]["rate"]),
        "final_controls": json.dumps([float(x) for x in result.mean]),
        "cpu_s": repr(time.process_time() - c0),
    }


def run_learners(
    out: str | Path,
    learners: Sequence[str],
    *,
    sessions: int,
    max_rollouts: int,
    world_params: dict[str, Any],
    trials: int = 20,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run every (learner, session) not yet in ``out/sessions.csv`` (resumable), then write the
    summary (``summary.json``, ``learners-cloth.md``) and the figures; returns the summary."""
    if sessions < 1 or max_rollouts < 1 or trials < 1:
        raise KnitcapError("--sessions, --max-rollouts and --trials must be >= 1")
    out = Path(out)
    table = ResultsCSV(out / "sessions.csv", COLUMNS, ("learner", "session"))
    _check_settings(out, learners, max_rollouts, world_params, trials, seed)
    done = table.done()
    key = world_key(world_params)
    tasks = [
        (learner, i, seeds.study_session_seed(seed, i), max_rollouts, key, trials)
        for i in range(sessions)
        for learner in learners
        if (learner, str(i)) not in done
    ]
    t0 = time.perf_counter()
    run_tasks(
        run_session,
        tasks,
        lambda _t, row: table.append([row]),
        workers=workers,
        scheduler=scheduler,
        progress="cloth learners (sessions)" if progress else None,
    )
    rows = [r for r in table.rows() if r["learner"] in learners and int(r["session"]) < sessions]
    summary = summarise(rows, learners, max_rollouts)
    summary.update(
        schema=SCHEMA,
        sessions=sessions,
        max_rollouts=max_rollouts,
        trials=trials,
        seed=seed,
        world_params=world_params,
        wall_s_this_run=time.perf_counter() - t0,
    )
    from knitcap.fileio import write_bytes_atomic, write_json_atomic
    from knitcap.studies.cloth.learners_report import markdown, plot_learners

    write_json_atomic(jsonable(summary), out / "summary.json")
    write_bytes_atomic(markdown(summary).encode(), out / "learners-cloth.md")
    plot_learners(rows, learners, max_rollouts, out / "learners-cloth.png")
    if echo is not None:
        echo(markdown(summary))
    return summary


def _check_settings(
    out: Path,
    learners: Sequence[str],
    max_rollouts: int,
    world_params: dict[str, Any],
    trials: int,
    seed: int,
) -> None:
    """Refuse to resume a study into a folder made with other settings (its rows would mix)."""
    from knitcap.fileio import write_json_atomic

    path = out / "settings.json"
    world = cached_world(world_key(world_params))
    mine = {
        "max_rollouts": max_rollouts,
        "world_params": world_params,
        "trials": trials,
        "seed": seed,
        "learners": {name: LEARNERS[name] for name in learners},
        "world": {"params": world.params.to_dict(), "variability": world.variability.to_dict()},
    }
    if path.exists():
        try:
            theirs = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise KnitcapError(f"cannot read {path}: {exc}") from None
        diff = sorted(k for k in mine if k != "learners" and theirs.get(k) != mine[k])
        if diff:
            raise KnitcapError(
                f"{out} holds a study with other settings ({', '.join(diff)}); give another --out"
            )
        return
    write_json_atomic(mine, path)


def summarise(rows: Sequence[dict[str, str]], learners: Sequence[str], max_rollouts: int) -> dict[str, Any]:
    """Per learner: the stop rule reached (rate), rollouts to it (median with interval, sessions that
    did not reach it counted as never), the final policy's success and perfect rates (pooled over
    all trials, and the mean of the sessions' rates); and paired tests between the learners."""
    by: dict[str, dict[int, dict[str, str]]] = {name: {} for name in learners}
    for r in rows:
        by[r["learner"]][int(r["session"])] = r
    per = {}
    for name in learners:
        mine = [by[name][i] for i in sorted(by[name])]
        reached = [r["reached_stop_rule"] == "1" for r in mine]
        rollouts = [float(r["rollouts"]) if ok else math.inf for r, ok in zip(mine, reached, strict=True)]
        med, lo, hi = stats.median_interval(rollouts)
        k = sum(int(r["successes"]) for r in mine)
        kp = sum(int(r["perfects"]) for r in mine)
        n = sum(int(r["trials"]) for r in mine)
        rates = np.array([float(r["success_rate"]) for r in mine]) if mine else np.array([])
        stopped = [float(r["success_rate"]) for r, ok in zip(mine, reached, strict=True) if ok]
        per[name] = {
            "sessions": len(mine),
            "reached_stop_rule": stats.rate(reached),
            # the rule met while the final mean succeeds in less than half of its trials
            "poor_policy_at_stop": stats.rate([x < 0.5 for x in stopped]),
            "rollouts_median": med,
            "rollouts_ci95": [lo, hi],
            "rollouts_mean_reached": float(np.mean([r for r in rollouts if math.isfinite(r)]))
            if any(reached)
            else None,
            "final_success_pooled": {
                "k": k,
                "n": n,
                "rate": k / n if n else math.nan,
                "ci95": list(stats.wilson(k, n)),
            },
            "final_perfect_pooled": {
                "k": kp,
                "n": n,
                "rate": kp / n if n else math.nan,
                "ci95": list(stats.wilson(kp, n)),
            },
            "final_success_mean": float(rates.mean()) if rates.size else None,
            "final_success_sd": float(rates.std(ddof=1)) if rates.size > 1 else None,
            "final_success_median": float(np.median(rates)) if rates.size else None,
            "first_generation_successes_mean": float(
                np.mean([int(r["successes_first_generation"]) for r in mine])
            )
            if mine
            else None,
            "cpu_s_mean": float(np.mean([float(r["cpu_s"]) for r in mine])) if mine else None,
        }
    tests = []
    for i, a in enumerate(learners):
        for b in learners[i + 1 :]:
            common = sorted(set(by[a]) & set(by[b]))
            if not common:
                continue
            ra = [by[a][s] for s in common]
            rb = [by[b][s] for s in common]

            def roll(rs: list[dict[str, str]]) -> list[float]:
                return [float(r["rollouts"]) if r["reached_stop_rule"] == "1" else math.inf for r in rs]

            tests.append(
                {
                    "a": a,
                    "b": b,
                    "pairs": len(common),
                    "rollouts_rank_test": stats.paired_rank_test(roll(ra), roll(rb), cap=max_rollouts + 1),
                    "reached_sign_test": stats.paired_sign_test(
                        [r["reached_stop_rule"] == "1" for r in ra],
                        [r["reached_stop_rule"] == "1" for r in rb],
                    ),
                    "final_success_rank_test": stats.paired_rank_test(
                        [float(r["success_rate"]) for r in ra], [float(r["success_rate"]) for r in rb]
                    ),
                }
            )
    return {"learners": per, "paired_tests": tests}
