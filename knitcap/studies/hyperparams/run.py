"""Running the Fig. 8 study: a setting and a chunk of sessions a task, on either engine."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from knitcap.checks import check_choice, check_int, check_seed
from knitcap.errors import KnitcapError
from knitcap.learn.config import ROLLOUTS_MAX
from knitcap.studies.hyperparams.panels import PANEL_KEYS, PANELS, session_seed, setting_parameters
from knitcap.studies.runner import check_execution, run_tasks

ENGINES = ("batched", "pycma")
BATCHED_CHUNK = 250
PYCMA_CHUNK = 20
SESSIONS_MAX = 1_000_000


@dataclass(frozen=True)
class Task:
    """A chunk of sessions of one setting, run by one engine."""

    panel: str
    setting: int
    start: int
    stop: int
    engine: str
    study_seed: int
    max_rollouts: int
    geometry: str = ""  # the toy geometry as JSON, loaded once per study ("" = the default file)

    @property
    def seeds(self) -> list[int]:
        return [
            session_seed(self.study_seed, self.panel, self.setting, s) for s in range(self.start, self.stop)
        ]


def _world(sigma_delay: float, geometry: str = "") -> Any:
    from knitcap.worlds.toy import ToyGeometry, ToyWorld

    g = ToyGeometry.from_dict(json.loads(geometry)) if geometry else ToyGeometry.load()
    return ToyWorld(replace(g, sigma_delay=float(sigma_delay)))


def run_task(task: Task) -> tuple[Task, list[float]]:
    """Run the sessions of a task; rollouts to solve per session (NaN when unsolved)."""
    p = setting_parameters(task.panel, task.setting, task.geometry)
    seeds = task.seeds
    world = _world(p["sigma_delay"], task.geometry)
    from knitcap.learn.config import SessionConfig

    flat = {k: v for k, v in p.items() if k != "sigma_delay"}
    if task.engine == "batched":
        from knitcap.learn.batched import run_sessions
        from knitcap.worlds.toy_batched import BatchedToy

        cfg = SessionConfig.from_flat({**flat, "max_rollouts": task.max_rollouts}, others="ignore")
        return task, [float(v) for v in run_sessions(cfg, seeds, BatchedToy(world))]
    from knitcap.learn.session import LearningSession

    out = []
    for seed in seeds:
        cfg = SessionConfig.from_flat(
            {**flat, "seed": seed, "max_rollouts": task.max_rollouts, "stop_rule": "success-region"},
            others="ignore",
        )
        r = LearningSession.create(world, cfg).run()
        out.append(float(r.rollouts) if r.solved else math.nan)
    return task, out


def plan_tasks(
    panels: Sequence[str],
    sessions: int,
    engine: str,
    study_seed: int,
    max_rollouts: int,
    include_pycma_only: bool = True,
    geometry: str = "",
) -> list[Task]:
    """Every (setting, chunk) of the study; lq always on pycma (or left out)."""
    tasks = []
    for key in panels:
        for i, s in enumerate(PANELS[key].settings):
            if s.pycma_only and not include_pycma_only:
                continue
            eng = "pycma" if s.pycma_only else engine
            chunk = BATCHED_CHUNK if eng == "batched" else PYCMA_CHUNK
            for a in range(0, sessions, chunk):
                tasks.append(
                    Task(key, i, a, min(sessions, a + chunk), eng, study_seed, max_rollouts, geometry)
                )
    # the slow tasks first, so that the workers finish together
    return sorted(tasks, key=lambda t: (t.engine != "pycma", PANEL_KEYS.index(t.panel), t.setting, t.start))


@dataclass
class StudyResult:
    """Rollouts to solve (NaN = unsolved) per panel and setting, with the run's metadata."""

    panels: list[str]
    sessions: int
    max_rollouts: int
    engine: str
    seed: int
    rollouts: dict[tuple[str, int], np.ndarray]
    seeds: dict[tuple[str, int], list[int]]
    wall_s: float = 0.0
    workers: str = ""
    geometry: dict[str, Any] = field(default_factory=dict)

    def engine_of(self, panel: str, setting: int) -> str:
        return "pycma" if PANELS[panel].settings[setting].pycma_only else self.engine


def check_options(
    panels: Sequence[str],
    *,
    sessions: int,
    max_rollouts: int,
    engine: str,
    seed: int,
    workers: int | None,
    scheduler: str | None,
) -> None:
    """Raise a KnitcapError with a one-line message for any impossible study option."""
    check_choice("--engine", engine, ENGINES)
    check_int("--sessions", sessions, 1, SESSIONS_MAX)
    check_int("--max-rollouts", max_rollouts, 1, ROLLOUTS_MAX)
    check_seed("--seed", seed)
    check_execution(workers, scheduler)
    for p in panels:
        if p not in PANELS:
            raise KnitcapError(f"unknown panel {p!r}; choose from a, b, c, d, e, f")


def run_study(
    panels: Sequence[str] = PANEL_KEYS,
    *,
    sessions: int = 1000,
    max_rollouts: int = 300,
    engine: str = "batched",
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    include_pycma_only: bool = True,
) -> StudyResult:
    """Run the panels of Fig. 8 (§VII-B), with a progress bar of sessions if ``progress``.
    ``include_pycma_only=False`` leaves out the settings only pycma runs (lq; their rows stay
    unsolved), for timing the batched engine alone."""
    check_options(
        panels,
        sessions=sessions,
        max_rollouts=max_rollouts,
        engine=engine,
        seed=seed,
        workers=workers,
        scheduler=scheduler,
    )
    panels = list(panels)
    nworkers = check_execution(workers, scheduler)
    from knitcap.worlds.toy import ToyGeometry

    geometry = ToyGeometry.load().to_dict()  # once, so that every task uses the same toy world
    tasks = plan_tasks(
        panels, int(sessions), engine, int(seed), int(max_rollouts), include_pycma_only, json.dumps(geometry)
    )
    res = StudyResult(
        panels,
        int(sessions),
        int(max_rollouts),
        engine,
        int(seed),
        {},
        {},
        workers=scheduler or f"{nworkers} local",
        geometry=geometry,
    )
    for key in panels:
        for i in range(len(PANELS[key].settings)):
            res.rollouts[(key, i)] = np.full(int(sessions), np.nan)
            res.seeds[(key, i)] = [session_seed(int(seed), key, i, s) for s in range(int(sessions))]

    def done(task: Task, values: list[float]) -> None:
        res.rollouts[(task.panel, task.setting)][task.start : task.stop] = values

    t0 = time.perf_counter()
    run_tasks(
        run_task,
        tasks,
        lambda t, r: done(*r),
        workers=nworkers,
        scheduler=scheduler,
        progress="fig8 sessions" if progress else None,
        units=lambda t: t.stop - t.start,
    )
    res.wall_s = time.perf_counter() - t0
    return res
