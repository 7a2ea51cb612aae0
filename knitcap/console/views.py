"""The console's JSON views: what the page shows, built from the open session and the job board.

* :func:`state`: everything the page shows (``GET /api/state``; every POST answers with it):
  ``version`` (bumped by every change), ``phase`` (:func:`phase`), ``message``, ``driver``,
  ``session``, ``job`` (the active one), ``next`` (the one the operator runs next), ``queue`` and
  ``evaluation``;
* :func:`queue`: the current generation's rollouts, labelled ones from the store and the pending
  ones from the board;
* :func:`figure_data`: a snapshot of what the live figures draw (:mod:`knitcap.console.figures`).

Phases: ``setup`` (no session), ``preparing`` / ``running`` (the robot moves), ``label`` (an
execution waits for its label), ``evaluating`` (an evaluation is open), ``finished`` (the stop
rule fired), ``ready``.
"""

from __future__ import annotations

from typing import Any, Protocol

from knitcap.console import evaluation as evaluation_mode
from knitcap.console.evaluation import Evaluation
from knitcap.console.jobs import Job, JobBoard, rollout_key
from knitcap.console.journal import Journal
from knitcap.head.model import HeadModel
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.store import Store
from knitcap.worlds.robot.driver import RobotDriver


class Console(Protocol):
    """What the views (and the export) read of the console (:class:`knitcap.console.core.Console`)."""

    session: Any
    session_head: HeadModel | None
    evaluation: Evaluation | None
    board: JobBoard
    store: Store
    journal: Journal
    driver: RobotDriver
    version: int
    message: str
    duration: float
    samples: int

    def trajectory_of(self, controls: Any) -> DualArmTrajectory: ...


def next_job(con: Console) -> Job | None:
    """The job the operator runs next: an open evaluation's next trial, else the queue's first."""
    if con.session is None:
        return None
    if con.evaluation is not None and not con.evaluation.closed:
        return con.board.pending("trial")
    if con.session.finished:
        return None
    return con.board.pending("rollout")


def phase(con: Console) -> str:
    """The console's phase (module docstring)."""
    if con.session is None:
        return "setup"
    a = con.board.active
    if a is not None and a.moving:
        return a.phase
    if a is not None and a.phase == "executed":
        return "label"
    if con.evaluation is not None and not con.evaluation.closed:
        return "evaluating"
    if con.session.finished:
        return "finished"
    return "ready"


def queue(con: Console) -> list[dict[str, Any]]:
    """The current generation's rollouts: labelled ones of the generation, then the pending ones."""
    if con.session is None:
        return []
    s = con.session
    rows = []
    for r in con.store.rollouts(s.id, gen=s.generation + 1):
        job = con.board.jobs.get(rollout_key(r.id))
        rows.append(
            {
                "key": rollout_key(r.id),
                "path": f"/api/rollouts/{r.id}",
                "rollout_id": r.id,
                "index": r.rollout_index,
                "batch": r.batch,
                "position": r.pos,
                "phase": job.phase if job is not None else ("labelled" if r.status == "done" else "planned"),
                "label": r.outcome,
                "theta_fail": r.theta_fail,
                "f": r.f,
            }
        )
    return rows


def evaluation(con: Console) -> dict[str, Any] | None:
    """The open (or last) evaluation's tally, None without one."""
    ev = con.evaluation
    if ev is None:
        return None
    return evaluation_mode.summary(ev, con.board.trials(ev.id))


def session(con: Console) -> dict[str, Any] | None:
    """The open session: its progress, configuration, mean and best rollout."""
    s = con.session
    if s is None:
        return None
    res = s.result()
    return {
        "id": s.id,
        "finished": s.finished,
        "solved": s.solved,
        "stop_reason": s.stop_reason,
        "generation": s.generation,
        "rollouts": s.n_rollouts,
        "lambda": s.config.lam,
        "n_controls": s.config.n_controls,
        "sigma0": s.config.sigma0,
        "surrogate": s.config.surrogate.name,
        "surrogate_params": s.config.surrogate.params,
        "config": s.config.to_flat(),
        "seed": s.config.seed,
        "max_rollouts": s.config.max_rollouts,
        "mean": [float(c) for c in s.mean],
        "best_f": res.best_f,
        "best_controls": res.best_controls,
        "head": None if con.session_head is None else con.session_head.to_dict(),
    }


def state(con: Console) -> dict[str, Any]:
    """Everything the page shows, as JSON (module docstring); called under the console's lock."""
    status = con.driver.status()
    st: dict[str, Any] = {
        "version": con.version,
        "phase": phase(con),
        "message": con.message,
        "driver": {**con.driver.describe(), **status.to_dict()},
        "session": None,
        "job": None,
        "next": None,
        "queue": [],
        "evaluation": None,
    }
    if con.session is None:
        return st
    st["session"] = session(con)
    a = con.board.active
    if a is not None:
        st["job"] = a.summary()
        if a.phase == "running":
            st["job"]["theta"] = status.theta if status.theta is not None else a.theta
    nxt = next_job(con)
    st["next"] = None if nxt is None else nxt.summary()
    st["queue"] = queue(con)
    st["evaluation"] = evaluation(con)
    return st


def figure_data(con: Console) -> dict[str, Any]:
    """A snapshot of what the figures draw (taken under the lock, drawn outside it)."""
    if con.session is None:
        return {"session": None}
    s = con.session
    a = con.board.active or next_job(con)
    return {
        "session": s.id,
        "version": con.version,
        "rollouts": con.store.rollouts(s.id),
        "lam": s.config.lam,
        "mean": [float(c) for c in s.mean],
        "best": s.result().best_controls,
        "current": None if a is None else [float(c) for c in a.controls],
        "current_label": None if a is None else a.key,
        "current_theta": None if a is None else a.theta,
        "head": con.session_head,
        "duration": con.duration,
        "samples": con.samples,
    }
