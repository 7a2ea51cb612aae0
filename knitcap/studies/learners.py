"""Rollouts to success on the project's toy: the paper's learner against the failure-structure
learner (issue 9; docs/results/learners.md).

Each session is the toy session of :mod:`knitcap.studies.learner_runs` (a
:class:`~knitcap.learn.session.LearningSession` with the success-region stop rule, budget 300).
Two groups of settings:

* the **headline** (:func:`headline_settings`): paper against failure structure without delay,
  with the toy's delay (pi/16) and with pi/8, and the whole-window variant;
* the **robustness panel** (:func:`robustness_settings`): delays pi/4 and pi/2, label noise 5, 10
  and 20 % (:class:`~knitcap.worlds.noisy.NoisyWorld`, mode ``"false-failure"``: with that
  probability a rollout is reported as a failure at an angle uniform in [0, pi]; the stop rule
  uses the true tube), other tube shapes (:data:`SHAPES`), and plain Active-CMA-ES and lq-CMA-ES.

Session i of every setting has the seed ``knitcap.seeds.study_session_seed(study seed, i)``, so
the learners are compared on the same starting means and rollout seeds. The study runs on the
shared runner (:func:`knitcap.studies.runner.run_tasks`: local processes or Dask), in interleaved
chunks (:func:`plan`) so that a run stopped early has the same share of every setting done, and
each finished chunk is appended to the resumable ``learners-sessions.csv``
(:class:`~knitcap.studies.runner.ResultsCSV`); the results do not depend on the number of
workers. Run it with ``knitcap study learners-toy``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from knitcap import seeds
from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic
from knitcap.studies.learner_runs import (
    BUDGET,
    LEARNERS,
    json_ready,
    learner_spec,
    median_text,
    pct,
    run_session,
    summarize,
)
from knitcap.studies.runner import ResultsCSV, run_tasks

PI = math.pi
SHAPES: dict[str, dict[str, float]] = {
    "default": {},
    "shifted": {"offset": 0.6, "amplitude": 0.2, "frequency": 2.0, "phase": 1.0},
    "wavy": {"offset": 0.8, "amplitude": 0.12, "frequency": 4.0, "phase": 0.5},
    "narrow": {"half_width": 0.12},
}
"""Tube variants: ``shifted`` phi_c = 0.6 + 0.2 sin(2 theta + 1); ``wavy`` 0.8 + 0.12 sin(4 theta +
0.5) (four changes of direction); ``narrow`` the default centre line with half-width 0.12."""
CSV_HEADER = ("setting", "group", "learner", "condition", "session", "seed", "rollouts_to_solve")
SESSIONS_CSV = "learners-sessions.csv"


def setting_world(shape: str = "default", sigma_delay: float | None = None, noise: float = 0.0) -> Any:
    """The toy world with tube ``shape`` (:data:`SHAPES`), delay ``sigma_delay`` (None: the
    geometry's) and label noise (mode ``"false-failure"``)."""
    from knitcap.worlds.noisy import NoisyWorld
    from knitcap.worlds.toy import ToyGeometry, ToyWorld

    if shape not in SHAPES:
        raise KnitcapError(f"unknown tube shape {shape!r}; choose one of {', '.join(SHAPES)}")
    g = replace(ToyGeometry.load(), **SHAPES[shape])
    if sigma_delay is not None:
        g = replace(g, sigma_delay=float(sigma_delay))
    world = ToyWorld(g)
    return NoisyWorld(world, noise, mode="false-failure") if noise > 0 else world


# -- settings -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Setting:
    """One row of the comparison: a learner in a world."""

    group: str
    learner: str
    sigma_delay: float | None = None
    noise: float = 0.0
    shape: str = "default"
    label: str = ""
    sessions: int | None = None  # None: the study's number

    @property
    def key(self) -> str:
        sd = "geometry" if self.sigma_delay is None else f"{self.sigma_delay:.4f}"
        return f"{self.group}|{self.learner}|sd={sd}|noise={self.noise}|shape={self.shape}"


def headline_settings(sessions: int = 1000, window_sessions: int = 250) -> list[Setting]:
    """The main comparison: paper vs failure-structure, without delay, with the toy's delay
    (pi/16) and with pi/8 (half the sessions there), plus the whole-window variant with
    ``window_sessions``."""
    out = []
    for lbl, sd in (("no delay", 0.0), ("σ_delay = π/16 (toy default)", None), ("σ_delay = π/8", PI / 8)):
        half = 2 if sd == PI / 8 else 1
        for learner in ("paper", "failure"):
            out.append(Setting("headline", learner, sd, label=lbl, sessions=max(1, sessions // half)))
        out.append(
            Setting("headline", "failure-window", sd, label=lbl, sessions=max(1, window_sessions // half))
        )
    return out


def robustness_settings(sessions: int, window_sessions: int = 30) -> list[Setting]:
    """The robustness panel: larger delays, label noise, other tube shapes (``sessions`` each,
    the whole-window variant ``window_sessions``); plus none and lq at the default settings."""
    out = []
    learners = (("paper", sessions), ("failure", sessions), ("failure-window", window_sessions))
    for lbl, sd in (("σ_delay = π/4", PI / 4), ("σ_delay = π/2", PI / 2)):
        for learner, n in learners:
            out.append(Setting("delay", learner, sd, label=lbl, sessions=n))
    for noise in (0.05, 0.1, 0.2):
        for learner, n in learners:
            out.append(Setting("noise", learner, None, noise, label=f"label noise {noise:g}", sessions=n))
    for shape in ("shifted", "wavy", "narrow"):
        for learner, n in learners:
            out.append(Setting("shape", learner, None, shape=shape, label=f"tube {shape}", sessions=n))
    for learner in ("none", "lq"):
        out.append(
            Setting("baselines", learner, None, label="σ_delay = π/16 (toy default)", sessions=sessions)
        )
    return out


def all_settings(headline: int, robustness: int) -> list[Setting]:
    """The headline comparison (``headline`` sessions per setting, half that at pi/8) and the
    robustness panel (``robustness`` sessions per setting)."""
    return headline_settings(headline) + robustness_settings(robustness)


def session_seed(study_seed: int, index: int) -> int:
    """The seed of session ``index`` (the same in every setting: paired comparisons)."""
    return seeds.study_session_seed(study_seed, index)


# -- tasks ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ToyTask:
    """A chunk of sessions of one setting (picklable, for the runner)."""

    setting: Setting
    first: int
    seeds: tuple[int, ...]
    max_rollouts: int = BUDGET
    params: tuple[tuple[str, Any], ...] = ()


def run_toy_task(task: ToyTask) -> list[float]:
    """Rollouts to solve (NaN: unsolved) of each session of ``task``."""
    st = task.setting
    world = setting_world(st.shape, st.sigma_delay, st.noise)
    spec = learner_spec(st.learner, dict(task.params))
    return [run_session(spec, world, s, max_rollouts=task.max_rollouts).to_solve for s in task.seeds]


def plan(settings: Sequence[Setting], sessions: int, study_seed: int, chunk: int) -> list[ToyTask]:
    """Every chunk of sessions, interleaved so that all settings advance at the same pace: a run
    stopped early has the same fraction of every setting done."""
    tasks = []
    for st in settings:
        n = st.sessions or sessions
        ss = [session_seed(study_seed, i) for i in range(n)]
        for a in range(0, n, chunk):
            tasks.append((a / n, ToyTask(st, a, tuple(ss[a : a + chunk]))))
    order = sorted(range(len(tasks)), key=lambda i: (tasks[i][0], i))
    return [tasks[i][1] for i in order]


@dataclass
class LearnersResult:
    """Rollouts to solve per setting (NaN = unsolved) and the run's metadata."""

    settings: list[Setting]
    rollouts: dict[str, list[float]]
    seeds: dict[str, list[int]]
    study_seed: int
    max_rollouts: int
    params: dict[str, Any]
    wall_s: float
    cpu_note: str = field(default="")


def results_csv(path: Path) -> ResultsCSV:
    """The resumable table of the study's sessions (one row a session)."""
    return ResultsCSV(path, CSV_HEADER, ("setting", "session"))


def run_study(
    settings: Sequence[Setting],
    sessions: int,
    *,
    study_seed: int = 1,
    max_rollouts: int = BUDGET,
    workers: int = 1,
    scheduler: str | None = None,
    chunk: int = 10,
    params: dict[str, Any] | None = None,
    progress: bool = True,
    csv_path: Path | None = None,
) -> LearnersResult:
    """Run every setting (``sessions`` each unless a setting says otherwise) in interleaved chunks
    (:func:`plan`) on the shared runner. With ``csv_path`` each finished chunk is appended to that
    CSV at once and sessions already in it are not run again (an interrupted run continues where
    it stopped). ``params`` (flat ``failure_*`` names) go to the failure-structure learners."""
    if sessions < 1 or chunk < 1:
        raise KnitcapError("sessions and chunk must be positive")
    params = dict(params or {})
    for st in settings:
        learner_spec(st.learner, params)  # a bad learner or parameter fails before any work
    results: dict[str, dict[int, float]] = {st.key: {} for st in settings}
    table = results_csv(csv_path) if csv_path is not None else None
    if table is not None:
        for key, i, v in _read_rows(table):
            if key in results:
                results[key][i] = v
    pending = []
    for t in plan(settings, sessions, study_seed, chunk):
        missing = [j for j in range(len(t.seeds)) if t.first + j not in results[t.setting.key]]
        if missing:
            pending.append(replace(t, max_rollouts=max_rollouts, params=tuple(sorted(params.items()))))
    t0 = time.perf_counter()

    def done(task: ToyTask, vals: list[float]) -> None:
        st = task.setting
        rows = []
        for j, (sd, v) in enumerate(zip(task.seeds, vals, strict=True)):
            if task.first + j in results[st.key]:
                continue
            results[st.key][task.first + j] = v
            rows.append(
                {
                    "setting": st.key,
                    "group": st.group,
                    "learner": st.learner,
                    "condition": st.label,
                    "session": task.first + j,
                    "seed": sd,
                    "rollouts_to_solve": "" if math.isnan(v) else int(v),
                }
            )
        if table is not None and rows:
            table.append(rows)

    run_tasks(
        run_toy_task,
        pending,
        done,
        workers=workers,
        scheduler=scheduler,
        progress="learner sessions" if progress else None,
        units=lambda t: len(t.seeds),
    )
    return _result(settings, results, study_seed, max_rollouts, params, time.perf_counter() - t0)


def _read_rows(table: ResultsCSV) -> list[tuple[str, int, float]]:
    return [
        (
            r["setting"],
            int(r["session"]),
            math.nan if r["rollouts_to_solve"] == "" else float(r["rollouts_to_solve"]),
        )
        for r in table.rows()
    ]


def _result(
    settings: Sequence[Setting],
    results: dict[str, dict[int, float]],
    study_seed: int,
    max_rollouts: int,
    params: dict[str, Any],
    wall: float,
) -> LearnersResult:
    """The sessions done of each setting: the leading run of session indices 0, 1, ... (a stopped
    run may have finished a few later chunks too; those are left out so that every setting is a
    prefix of the same seed sequence)."""
    rollouts: dict[str, list[float]] = {}
    sds: dict[str, list[int]] = {}
    for st in settings:
        d = results[st.key]
        n = 0
        while n in d and n < (st.sessions or math.inf):
            n += 1
        rollouts[st.key] = [d[i] for i in range(n)]
        sds[st.key] = [session_seed(study_seed, i) for i in range(n)]
    return LearnersResult(list(settings), rollouts, sds, study_seed, max_rollouts, params, wall)


def load_study(csv_path: Path, settings: Sequence[Setting], study_seed: int = 1) -> LearnersResult:
    """The result of a (possibly partial) run from its CSV."""
    results: dict[str, dict[int, float]] = {st.key: {} for st in settings}
    for key, i, v in _read_rows(results_csv(csv_path)):
        if key in results:
            results[key][i] = v
    return _result(settings, results, study_seed, BUDGET, {}, math.nan)


# -- outputs ------------------------------------------------------------------------------------------
def table_rows(res: LearnersResult) -> list[dict[str, Any]]:
    """One summary row per setting."""
    rows = []
    for st in res.settings:
        s = summarize(res.rollouts[st.key], res.max_rollouts)
        rows.append(
            {
                "group": st.group,
                "condition": st.label,
                "learner": st.learner,
                "sigma_delay": st.sigma_delay,
                "noise": st.noise,
                "shape": st.shape,
                **s,
            }
        )
    return rows


def markdown_table(res: LearnersResult, groups: Sequence[str] | None = None) -> str:
    """The summary as a Markdown table."""
    lines = [
        "| condition | learner | sessions | solved ≤ 150 (95 % CI) | solved ≤ 300 (95 % CI) "
        "| median rollouts |",
        "|---|---|---|---|---|---|",
    ]
    for r in table_rows(res):
        if groups is not None and r["group"] not in groups:
            continue
        c150, c300 = r.get("ci_150", [math.nan] * 2), r.get("ci_300", [math.nan] * 2)
        lines.append(
            f"| {r['condition']} | {LEARNERS[r['learner']]} | {r['sessions']} | "
            f"{pct(r.get('solved_150', math.nan))} ({pct(c150[0])}–{pct(c150[1])}) | "
            f"{pct(r.get('solved_300', math.nan))} ({pct(c300[0])}–{pct(c300[1])}) | "
            f"{median_text(r['median'], res.max_rollouts)} |"
        )
    return "\n".join(lines)


def write_outputs(res: LearnersResult, out: Path, name: str = "learners") -> list[Path]:
    """JSON (summary and metadata) and a Markdown table under ``out`` (the sessions are in the
    run's own CSV)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.json", out / f"{name}.md"]
    meta = {
        "study_seed": res.study_seed,
        "max_rollouts": res.max_rollouts,
        "params": res.params,
        "wall_s": None if math.isnan(res.wall_s) else res.wall_s,
        "settings": [asdict(s) for s in res.settings],
        "summary": table_rows(res),
    }
    write_bytes_atomic((json.dumps(json_ready(meta), indent=1, allow_nan=False) + "\n").encode(), paths[0])
    write_bytes_atomic((markdown_table(res) + "\n").encode(), paths[1])
    return paths


def write_all(res: LearnersResult, out: Path, figures: Path) -> list[Path]:
    """Tables (JSON, Markdown) and the figures of a run."""
    from knitcap.studies.learner_plots import plot_curves

    paths = write_outputs(res, out, "learners")
    figures.mkdir(parents=True, exist_ok=True)
    n = {st.group: len(res.rollouts[st.key]) for st in res.settings if st.learner == "paper"}
    curves = [(st.label, st.group, st.learner, res.rollouts[st.key]) for st in res.settings]
    head = figures / "learners-headline.png"
    plot_curves(
        [c for c in curves if c[1] == "headline"],
        head,
        "toy world: sessions solved against real rollouts (paper's learner vs failure structure)",
        res.max_rollouts,
    )
    robust = figures / "learners-robustness.png"
    plot_curves(
        [c for c in curves if c[1] in ("delay", "noise", "shape", "baselines")],
        robust,
        f"robustness ({n.get('delay', 0)} sessions per setting; the whole-window variant fewer: "
        "see the table)",
        res.max_rollouts,
    )
    return [*paths, head, robust]


def run_batched(
    sessions: int, study_seed: int = 1, sigma_delay: float | None = None, chunk: int = 50
) -> list[float]:
    """The failure-structure learner on the batched engine for the study's session seeds on the
    default toy: rollouts to solve per session (NaN when unsolved). The engine's random streams
    differ from pycma's, so it agrees with the pycma sessions in distribution only."""
    from knitcap.learn.batched import run_sessions
    from knitcap.learn.config import SessionConfig
    from knitcap.worlds.toy_batched import BatchedToy

    world = BatchedToy(setting_world("default", sigma_delay))
    ss = [session_seed(study_seed, i) for i in range(sessions)]
    cfg = SessionConfig(surrogate="failure-structure")
    out: list[float] = []
    for a in range(0, sessions, chunk):
        res = run_sessions(cfg, ss[a : a + chunk], world)
        out.extend(float(v) for v in np.asarray(res, dtype=float))
    return out
