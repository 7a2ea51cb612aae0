"""Jobs: the executions an operator runs, stops and labels, and their state machine (paper §VII-C).

A *job* is one execution to be labelled: a rollout of the current generation (``rollout:<id>``)
or a trial of an evaluation (``trial:<evaluation>:<n>``). Its life::

    queued -> preparing -> running -> executed -> labelled
       ^          |           |           |
       +----------+ STOP      |           + retry (a STOP by mistake)
       +----------------------------------+
       + error (the driver failed; the job goes back to the queue)

A STOP while preparing (before the path started) or a retry puts the job back in the queue; a
STOP while running ends the path and keeps theta at the press. Only one job moves at a time.

:class:`JobBoard` holds the jobs of the open session and the one that is *active* (moving, or
executed and waiting for its label). Every transition is written to the
:class:`~knitcap.console.journal.Journal` before it is taken (the label through the session's
``report`` first), so :func:`replay` rebuilds each job's phase after a restart: run but not
finished means interrupted (back to the queue), executed but not labelled means waiting for its
label (with its STOP theta). Each request is idempotent per job: a second run of a job that moves
or waits, a second STOP, the same label again change nothing.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from knitcap.console.errors import ConsoleConflict
from knitcap.console.journal import Journal, JournalEvent, utc_now
from knitcap.errors import KnitcapError, StoreError
from knitcap.outcome import LABELS, Outcome
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.robot.driver import Execution, RobotDriver
from knitcap.worlds.robot.labels import outcome_from_label

MOVING = ("preparing", "running")
"""Phases in which the robot moves."""
BUSY = (*MOVING, "executed")
"""Phases in which a job holds the robot (moving, or executed and waiting for its label)."""


def rollout_key(rollout_id: int) -> str:
    """The job key of a rollout."""
    return f"rollout:{int(rollout_id)}"


def trial_key(evaluation: int, trial: int) -> str:
    """The job key of trial ``trial`` of evaluation ``evaluation``."""
    return f"trial:{int(evaluation)}:{int(trial)}"


@dataclass
class Job:
    """One execution to be labelled (module docstring)."""

    key: str
    kind: str
    controls: np.ndarray
    seed: int
    rollout_id: int | None = None
    generation: int | None = None
    position: int | None = None
    evaluation: int | None = None
    trial: int | None = None
    phase: str = "queued"
    attempt: int = 0
    theta: float | None = None
    execution: Execution | None = None
    label: str | None = None
    f: float | None = None
    note: str = ""
    started_at: str | None = None
    stopped_attempt: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def path(self) -> str:
        """The job's API path."""
        if self.kind == "rollout":
            return f"/api/rollouts/{self.rollout_id}"
        return f"/api/evaluations/{self.evaluation}/trials/{self.trial}"

    @property
    def moving(self) -> bool:
        return self.phase in MOVING

    @property
    def theta_fail(self) -> float | None:
        """theta_fail of a job labelled failed (the STOP theta, pi after the whole path, else the
        theta reached; :func:`~knitcap.worlds.robot.labels.outcome_from_label`)."""
        ex = self.execution
        if ex is None or self.label != "failed":
            return None
        if ex.stopped and ex.theta_stop is not None:
            return ex.theta_stop
        return math.pi if ex.completed else ex.theta_reached

    def summary(self) -> dict[str, Any]:
        """The job as JSON (the API's ``job`` and ``next``)."""
        sim = None
        if self.execution is not None:
            sim = self.execution.details.get("simulated")
        return {
            "key": self.key,
            "kind": self.kind,
            "path": self.path,
            "rollout_id": self.rollout_id,
            "generation": self.generation,
            "position": self.position,
            "evaluation": self.evaluation,
            "trial": self.trial,
            "phase": self.phase,
            "attempt": self.attempt,
            "theta": self.theta,
            "controls": [float(c) for c in self.controls],
            "label": self.label,
            "f": self.f,
            "note": self.note,
            "execution": None if self.execution is None else self.execution.to_dict(),
            "simulated": sim,
        }


def replay(job: Job, events: Iterable[JournalEvent]) -> None:
    """Set a job's phase from its journal events (after a restart; module docstring)."""
    for ev in events:
        if ev.kind == "run":
            job.attempt = int(ev.data.get("attempt", job.attempt + 1))
            job.phase = "interrupted"
            job.started_at = ev.at
        elif ev.kind == "stop":
            job.stopped_attempt = int(ev.data.get("attempt", job.attempt))
        elif ev.kind == "executed":
            job.execution = Execution.from_dict(ev.data["execution"])
            job.phase = "executed"
            job.theta = (
                job.execution.theta_stop
                if job.execution.theta_stop is not None
                else job.execution.theta_reached
            )
        elif ev.kind in ("aborted", "retry", "error"):
            job.phase = "queued"
            job.execution = None
            job.note = ev.data.get("message", ev.kind)
            if ev.kind == "retry":
                job.stopped_attempt = 0
        elif ev.kind == "label":
            job.phase = "labelled"
            job.label = ev.data.get("label")
            job.f = ev.data.get("f")
    if job.phase == "interrupted":
        job.phase = "queued"
        job.note = "interrupted by a restart of the console: place the cap and run it again"


Report = Callable[[Job, Outcome], float]
"""How a label reaches the learner: the session's ``report`` for a rollout, eq. (5)-(6) for a trial."""


class JobBoard:
    """The jobs of the open session, the active one, and the thread that executes it.

    ``lock`` is the console's lock (every method is called under it, except the execution
    thread, which takes it for each transition); ``changed(message)`` is called after every
    transition (the console bumps its state version)."""

    def __init__(
        self,
        journal: Journal,
        driver: RobotDriver,
        lock: threading.RLock,
        changed: Callable[[str | None], None],
    ) -> None:
        self.journal = journal
        self.driver = driver
        self._lock = lock
        self._changed = changed
        self.session_id: int | None = None
        self.jobs: dict[str, Job] = {}
        self.active: Job | None = None
        self._thread: threading.Thread | None = None

    # -- the board --------------------------------------------------------------------------------
    def reset(self, session_id: int) -> None:
        """Forget every job (another session was opened)."""
        self.session_id = int(session_id)
        self.jobs = {}
        self.active = None

    def replayed(self, job: Job) -> Job:
        """``job`` with its phase from the journal."""
        assert self.session_id is not None
        try:
            replay(job, self.journal.events(self.session_id, job=job.key))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, KnitcapError):
                raise
            raise StoreError(
                f"{self.journal.path}: the console's journal of {job.key} (session {self.session_id}) is "
                f"damaged ({type(exc).__name__}: {exc}); the console cannot replay this session"
            ) from None
        return job

    def set_batch(self, rollouts: list[Job]) -> None:
        """The rollouts of the current batch (the learning queue): known ones are kept, new ones
        replayed from the journal; evaluation trials stay."""
        jobs: dict[str, Job] = {}
        for job in rollouts:
            jobs[job.key] = self.jobs.get(job.key) or self.replayed(job)
        for key, job in self.jobs.items():
            if job.kind == "trial":
                jobs[key] = job
        self.jobs = jobs
        if self.active is not None and self.active.key not in jobs:
            self.active = None
        if self.active is None:
            self.active = next(
                (j for j in jobs.values() if j.phase == "executed" and j.kind == "rollout"), None
            )

    def set_trials(self, trials: list[Job]) -> None:
        """The trials of the open evaluation (replayed from the journal), replacing older ones."""
        self.jobs = {k: j for k, j in self.jobs.items() if j.kind != "trial"}
        for job in trials:
            self.jobs[job.key] = self.replayed(job)
            if job.phase == "executed" and self.active is None:
                self.active = job

    def trials(self, evaluation: int) -> list[Job]:
        """The trials of evaluation ``evaluation``, in order."""
        out = [j for j in self.jobs.values() if j.kind == "trial" and j.evaluation == evaluation]
        return sorted(out, key=lambda j: j.trial or 0)

    def pending(self, kind: str) -> Job | None:
        """The first job of ``kind`` that is not labelled."""
        jobs = self.trials_sorted() if kind == "trial" else self.jobs.values()
        return next((j for j in jobs if j.kind == kind and j.phase != "labelled"), None)

    def trials_sorted(self) -> list[Job]:
        return sorted((j for j in self.jobs.values() if j.kind == "trial"), key=lambda j: j.trial or 0)

    def moving(self) -> Job | None:
        """The job that moves now, if any."""
        a = self.active
        return a if a is not None and a.moving else None

    def busy(self) -> Job | None:
        """The job that holds the robot (moving, or executed and waiting for its label)."""
        a = self.active
        return a if a is not None and a.phase in BUSY else None

    # -- run --------------------------------------------------------------------------------------
    def run(self, job: Job, traj: DualArmTrajectory) -> bool:
        """Move to the start pose and execute ``job`` in the background. False when the press
        changes nothing (the job moves, waits for its label or is labelled)."""
        if job.phase in (*BUSY, "labelled"):
            return False
        other = self.busy()
        if other is not None and other is not job:
            raise ConsoleConflict(f"{other.key} is {other.phase}; finish it first")
        sid = self._sid()
        job.attempt += 1
        self.journal.add(
            sid, job.key, "run", {"attempt": job.attempt}, key=f"run:{sid}:{job.key}:{job.attempt}"
        )
        job.phase, job.theta, job.execution, job.note = "preparing", None, None, ""
        job.started_at = utc_now()
        self.active = job
        self._changed(None)
        arm = getattr(self.driver, "arm", None)
        if arm is not None:
            arm()  # a STOP from now on counts, even before the driver thread has begun
        self._thread = threading.Thread(
            target=self._execute, args=(job, traj, sid), name=f"knitcap-{job.key}", daemon=True
        )
        self._thread.start()
        return True

    def _execute(self, job: Job, traj: DualArmTrajectory, sid: int) -> None:
        def progress(t: float, theta: float) -> None:
            job.theta = theta

        try:
            self.driver.prepare(traj, seed=job.seed)
            if self.driver.status().state == "stopped" or getattr(self.driver, "stop_requested", False):
                self._abort(job, sid, "stopped before the path started: the rollout was not executed")
                return
            with self._lock:
                job.phase = "running"
                job.theta = 0.0
                self._changed(None)
            ex = self.driver.execute(traj, progress=progress)
        except Exception as exc:  # a driver failure must not lose the job: back to the queue
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            with self._lock:
                self.journal.add(sid, job.key, "error", {"message": f"robot error: {msg}"})
                job.phase, job.note = "queued", f"robot error: {msg}"
                if self.active is job:
                    self.active = None
                self._changed(job.note)
            return
        if ex.stopped and ex.theta_stop is None:
            self._abort(job, sid, "stopped before the path started: the rollout was not executed")
            return
        with self._lock:
            self.journal.add(
                sid,
                job.key,
                "executed",
                {"attempt": job.attempt, "execution": ex.to_dict()},
                key=f"executed:{sid}:{job.key}:{job.attempt}",
            )
            job.execution = ex
            job.theta = ex.theta_stop if ex.theta_stop is not None else ex.theta_reached
            job.phase = "executed"
            self._changed(None)

    def _abort(self, job: Job, sid: int, message: str) -> None:
        with self._lock:
            self.journal.add(sid, job.key, "aborted", {"attempt": job.attempt, "message": message})
            job.phase, job.note, job.execution = "queued", message, None
            if self.active is job:
                self.active = None
            self._changed(None)

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Wait until no job is moving (for tests and shutdown); True when idle."""
        t = self._thread
        if t is not None:
            t.join(timeout)
            return not t.is_alive()
        return True

    # -- STOP -------------------------------------------------------------------------------------
    def check_stop(self, job: Job) -> bool:
        """Whether a STOP of ``job`` is to be sent: True when it moves, False when it was stopped
        already (the same press again changes nothing); a job that does not move is a
        :class:`ConsoleConflict`, and nothing is stopped."""
        if job.moving and self.active is job:
            return True
        if job.stopped_attempt == job.attempt > 0 and job.phase in ("executed", "queued"):
            return False
        raise ConsoleConflict(f"{job.key} is {job.phase}, not moving: nothing was stopped")

    def pressed(self) -> tuple[Job, int] | None:
        """The job that moves and its attempt, read at a STOP press before the robot is stopped
        (without the lock: two attribute reads; :meth:`record_stop` journals the press for it)."""
        job = self.moving()
        return None if job is None else (job, job.attempt)

    def record_stop(self, theta: float | None, pressed: tuple[Job, int] | None = None) -> None:
        """Journal the STOP (theta at the press) of the job that moved at the press (``pressed``,
        from :meth:`pressed`) or, without it, of the job that moves now; the robot was stopped by
        the caller (``driver.stop()``, first of all).

        A stopped driver returns from ``execute`` at once, so the execution thread may journal the
        job ``executed`` (or ``aborted``) between the press and this call: the press is journalled
        all the same, for the attempt that moved when it came."""
        if pressed is None:
            pressed = self.pressed()
        if pressed is None or self.session_id is None:
            return
        job, attempt = pressed
        if job.attempt != attempt or job.phase not in (*MOVING, "executed", "queued"):
            return  # run again (or labelled) since the press: that attempt was not the one stopped
        self.journal.add(
            self.session_id,
            job.key,
            "stop",
            {"attempt": attempt, "theta": theta},
            key=f"stop:{self.session_id}:{job.key}:{attempt}",
        )
        job.stopped_attempt = attempt
        self._changed("stopped" if theta is None else f"stopped at theta = {theta:.3f} rad")

    # -- retry and label --------------------------------------------------------------------------
    def retry(self, job: Job) -> bool:
        """Discard the execution of an unlabelled job (a STOP by mistake); back to the queue.
        False when the job is queued already."""
        if job.phase == "queued":
            return False
        if job.phase != "executed":
            raise ConsoleConflict(
                f"{job.key} is {job.phase}; only an executed, unlabelled job can be run again"
            )
        sid = self._sid()
        self.journal.add(
            sid,
            job.key,
            "retry",
            {"attempt": job.attempt, "message": "run again"},
            key=f"retry:{sid}:{job.key}:{job.attempt}",
        )
        job.phase, job.execution, job.theta, job.note = "queued", None, None, "to be run again"
        job.stopped_attempt = 0
        if self.active is job:
            self.active = None
        self._changed(None)
        return True

    def label(self, job: Job, label: str, driver_name: str, report: Report) -> bool:
        """Label the executed ``job``: its outcome (:func:`outcome_from_label`) goes to ``report``,
        then to the journal. False when the job has this label already; a different label is a
        :class:`ConsoleConflict`."""
        if label not in LABELS:
            raise KnitcapError(f"label must be one of {', '.join(LABELS)}, got {label!r}")
        if job.phase == "labelled":
            if job.label != label:
                raise ConsoleConflict(f"{job.key} is already labelled {job.label}")
            return False
        if job.phase != "executed" or job.execution is None:
            raise ConsoleConflict(f"{job.key} has not been executed yet (it is {job.phase})")
        phi_mean = Policy(job.controls).phi_mean()
        outcome = outcome_from_label(
            label, phi_mean, job.execution, details={"driver": driver_name, "attempt": job.attempt}
        )
        f = report(job, outcome)
        sid = self._sid()
        self.journal.add(
            sid,
            job.key,
            "label",
            {"label": label, "f": f, "outcome": outcome.to_dict()},
            key=f"label:{sid}:{job.key}",
        )
        job.phase, job.label, job.f = "labelled", label, f
        if self.active is job:
            self.active = None
        return True

    def _sid(self) -> int:
        if self.session_id is None:
            raise ConsoleConflict("no session is open")
        return self.session_id
