"""The learners on the toy family (issue 16): many worlds, paired sessions, one row a session.

Each task is one world of a family (:mod:`knitcap.worlds.toy_family`) under one *condition*
(the world as drawn, or with its delay or label noise overridden) and one learner
(:data:`~knitcap.studies.learner_runs.LEARNERS`), run for ``sessions`` sessions
(:func:`~knitcap.studies.learner_runs.run_session`: a ``LearningSession`` with the
success-region stop rule and a budget of 300 real rollouts). Session i of world w has the seed
``knitcap.seeds.derive(study seed, STUDY_SESSION, w, i)`` for every learner and condition, so the
learners are paired by seed (the same starting mean, the same rollout seeds).

Every finished task appends its rows to ``DIR/sessions.csv`` (:data:`COLUMNS`: the world, its
parameters, the learner, the seed, rollouts to solve; a :class:`~knitcap.studies.runner.ResultsCSV`,
so a stopped study continues where it stopped and never runs a session twice), on the shared
runner (local processes or Dask); the numbers do not depend on the number of workers. The tables
and figures (:mod:`knitcap.studies.learners_family_report`) are made from that CSV.

Tune on the ``tuning`` family only; ``held-out`` is for measuring.

Run it with ``knitcap study learners --family held-out --worlds 200 --sessions 5 --out DIR``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from knitcap import seeds
from knitcap.checks import check_float, check_int, check_seed
from knitcap.errors import KnitcapError
from knitcap.studies.learner_runs import BUDGET, check_learners, learner_spec, run_session
from knitcap.studies.runner import ResultsCSV, run_tasks

WORLD_COLUMNS = (
    "half_width",
    "sigma_delay",
    "label_noise",
    "second_mode",
    "slack",
    "shapes",
    "centre_min",
    "centre_max",
)
COLUMNS = (
    "family",
    "world",
    "condition",
    "learner",
    "params",
    "session",
    "seed",
    "solved",
    "rollouts",
    "rollouts_to_solve",
    *WORLD_COLUMNS,
    "cpu_s",
)
"""The sessions table: one row a session (``rollouts_to_solve`` empty when unsolved within the
budget; ``rollouts`` the real rollouts used either way; ``cpu_s`` the session's CPU time)."""
KEY = ("family", "world", "condition", "learner", "params", "session")
SESSIONS_CSV = "sessions.csv"
OVERRIDES = ("sigma_delay", "label_noise")


def condition_name(overrides: Mapping[str, float]) -> str:
    """The condition's name: ``drawn``, or the overrides as ``sigma_delay=0.7854`` (4 decimals)."""
    if not overrides:
        return "drawn"
    return ",".join(f"{k}={float(v):.4f}" for k, v in sorted(overrides.items()))


def check_overrides(sigma_delay: float | None = None, label_noise: float | None = None) -> dict[str, float]:
    """The overrides of the drawn worlds, checked."""
    out: dict[str, float] = {}
    if sigma_delay is not None:
        out["sigma_delay"] = check_float("--sigma-delay", sigma_delay, 0.0, math.pi)
    if label_noise is not None:
        out["label_noise"] = check_float("--label-noise", label_noise, 0.0, 1.0)
    return out


def params_text(params: Mapping[str, Any]) -> str:
    """The failure-structure parameters of a row, as compact JSON ("" when none)."""
    return json.dumps(dict(sorted(params.items())), separators=(",", ":")) if params else ""


def session_seed(study_seed: int, world: int, index: int) -> int:
    """The seed of session ``index`` on world ``world`` (the same for every learner)."""
    return seeds.derive(study_seed, seeds.STUDY_SESSION, world, index)


@dataclass(frozen=True)
class FamilyTask:
    """``sessions`` sessions of one learner on one world under one condition (picklable)."""

    family: str
    world: int
    learner: str
    sessions: tuple[int, ...]
    overrides: tuple[tuple[str, float], ...] = ()
    study_seed: int = 1
    max_rollouts: int = BUDGET
    params: tuple[tuple[str, Any], ...] = ()


def make_family_world(family: str, world: int, overrides: Mapping[str, float] | None = None) -> Any:
    """World ``world`` of ``family`` with the condition's overrides (through the registry)."""
    from knitcap.worlds import make_world

    return make_world("toy-family", family=family, world=int(world), **dict(overrides or {}))


def run_family_task(task: FamilyTask) -> list[dict[str, Any]]:
    """The rows (:data:`COLUMNS`) of the task's sessions."""
    world = make_family_world(task.family, task.world, dict(task.overrides))
    params = dict(task.params)
    spec = learner_spec(task.learner, params)
    wp = world.parameters
    rows = []
    for i in task.sessions:
        s = session_seed(task.study_seed, task.world, i)
        r = run_session(spec, world, s, max_rollouts=task.max_rollouts)
        rows.append(
            {
                "family": task.family,
                "world": task.world,
                "condition": condition_name(dict(task.overrides)),
                "learner": task.learner,
                "params": params_text(params) if task.learner.startswith("failure") else "",
                "session": i,
                "seed": s,
                "solved": int(r.solved),
                "rollouts": r.rollouts,
                "rollouts_to_solve": r.rollouts if r.solved else "",
                **{k: _cell(wp[k]) for k in WORLD_COLUMNS},
                "cpu_s": f"{r.cpu_s:.3f}",
            }
        )
    return rows


def _cell(v: Any) -> Any:
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return repr(v)
    return v


def results_table(out: Path) -> ResultsCSV:
    """The study's resumable sessions table in ``out``."""
    return ResultsCSV(Path(out) / SESSIONS_CSV, COLUMNS, KEY)


def plan_family(
    family: str,
    worlds: Sequence[int],
    sessions: int,
    learners: Sequence[str],
    *,
    overrides: Mapping[str, float] | None = None,
    study_seed: int = 1,
    max_rollouts: int = BUDGET,
    params: Mapping[str, Any] | None = None,
    done: set[tuple[str, ...]] | None = None,
) -> list[FamilyTask]:
    """The tasks still to run, world by world (a stopped study has whole worlds done for every
    learner); ``done`` holds the keys (:data:`KEY`, as text) already in the table."""
    cond = condition_name(dict(overrides or {}))
    p = dict(params or {})
    ov = tuple(sorted((overrides or {}).items()))
    out = []
    for w in worlds:
        for learner in learners:
            ptext = params_text(p) if learner.startswith("failure") else ""
            pending = tuple(
                i
                for i in range(sessions)
                if done is None or (family, str(w), cond, learner, ptext, str(i)) not in done
            )
            if pending:
                out.append(
                    FamilyTask(
                        family,
                        int(w),
                        learner,
                        pending,
                        ov,
                        study_seed,
                        max_rollouts,
                        tuple(sorted(p.items())),
                    )
                )
    return out


def run_family_study(
    family: str,
    worlds: Sequence[int],
    sessions: int,
    learners: Sequence[str],
    out: Path,
    *,
    overrides: Mapping[str, float] | None = None,
    study_seed: int = 1,
    max_rollouts: int = BUDGET,
    params: Mapping[str, Any] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
) -> int:
    """Run (or continue) the study into ``out/sessions.csv`` (module docstring); returns the
    number of sessions run now."""
    from knitcap.worlds.toy_family import FAMILIES

    if family not in FAMILIES:
        raise KnitcapError(f"--family must be one of {', '.join(FAMILIES)}, got {family!r}")
    check_int("--sessions", sessions, 1, 100_000)
    check_int("--max-rollouts", max_rollouts, 1, 100_000)
    check_seed("--seed", study_seed)
    learners = check_learners(learners)
    p = dict(params or {})
    for learner in learners:
        learner_spec(learner, p)  # a bad parameter fails before any work
    if not worlds:
        raise KnitcapError("no worlds to run: give --worlds >= 1")
    table = results_table(out)
    tasks = plan_family(
        family,
        worlds,
        sessions,
        learners,
        overrides=overrides,
        study_seed=study_seed,
        max_rollouts=max_rollouts,
        params=p,
        done=table.done(),
    )
    make_family_world(family, worlds[0], overrides)  # bad overrides fail before any work
    n = 0

    def on_result(task: FamilyTask, rows: list[dict[str, Any]]) -> None:
        nonlocal n
        table.append(rows)
        n += len(rows)

    run_tasks(
        run_family_task,
        tasks,
        on_result,
        workers=workers,
        scheduler=scheduler,
        progress=f"{family} family sessions" if progress else None,
        units=lambda t: len(t.sessions),
    )
    return n
