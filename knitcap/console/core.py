"""The operator's console without the web: a learning session, a robot driver, the journal (§VII-C).

:class:`Console` is a small facade over the console's parts, one idea each:

* :mod:`~knitcap.console.sessions`: robot sessions in the store, new ones, resumed ones;
* :mod:`~knitcap.console.jobs`: the jobs (rollouts and trials) and their state machine, the
  execution thread, STOP;
* :mod:`~knitcap.console.evaluation`: evaluation mode (the optimized policy ten times, tallied);
* :mod:`~knitcap.console.views`: the JSON the page shows;
* :mod:`~knitcap.console.export`: the session's files;
* :mod:`~knitcap.console.journal`: every press in the store.

It joins a :class:`~knitcap.learn.session.LearningSession` (its step API, over the
:class:`~knitcap.store.Store`), a :class:`~knitcap.worlds.robot.driver.RobotDriver` and the
journal. Every request is idempotent per job: running a job that is already running or executed,
stopping twice, or labelling again with the same label changes nothing and answers with the state;
a different label for a labelled job, or a STOP of a job that does not move, is a
:class:`ConsoleConflict`. Every press is in the store before the call returns (labels through
``LearningSession.report``, everything else through the journal); a new :class:`Console` over the
same store resumes where the old one stood. A store the console cannot read (a damaged row) is
refused with one :class:`~knitcap.errors.StoreError` and left as it was.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from knitcap.console import evaluation as evaluation_mode
from knitcap.console import export as export_files
from knitcap.console import sessions, views
from knitcap.console.bounds import check_duration, check_id, check_samples
from knitcap.console.errors import ConsoleConflict, NotFound
from knitcap.console.evaluation import EVALUATION_TRIALS, Evaluation
from knitcap.console.jobs import Job, JobBoard, rollout_key, trial_key
from knitcap.console.journal import Journal
from knitcap.errors import KnitcapError, StoreError
from knitcap.head.model import HeadModel
from knitcap.head.standard import standard_head
from knitcap.outcome import Outcome, objective
from knitcap.policy.spline import Policy
from knitcap.policy.timing import DEFAULT_DURATION_S
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.store import Store
from knitcap.worlds.robot.driver import RobotDriver
from knitcap.worlds.robot.world import RobotWorld

__all__ = ["EVALUATION_TRIALS", "Console", "ConsoleConflict", "Job", "NotFound", "RobotWorld"]


class Console:
    """See the module docstring. ``head`` is the default head model of new sessions (a session
    may bring its own; without either, :func:`~knitcap.head.standard.standard_head`, unless
    ``require_head``); ``out`` the output folder of exports and trajectory files; ``duration``
    and ``samples`` the time (s) and the poses of a rollout's trajectory."""

    def __init__(
        self,
        store_path: str | Path,
        driver: RobotDriver,
        *,
        head: HeadModel | None = None,
        out: str | Path = "out/console",
        duration: float = DEFAULT_DURATION_S,
        samples: int = 100,
        require_head: bool = False,
        resume: bool = True,
    ) -> None:
        duration = check_duration(duration, "--duration")
        samples = check_samples(samples, "--samples")
        self.store_path = Path(store_path)
        self.driver = driver
        self.head = head
        self.out = Path(out)
        self.duration = float(duration)
        self.samples = int(samples)
        self.require_head = require_head
        self._lock = threading.RLock()
        self.session: Any = None
        self.session_head: HeadModel | None = None
        self.evaluation: Evaluation | None = None
        self.version = 0
        self.message = ""
        self._traj_cache: dict[str, DualArmTrajectory] = {}
        self.store = Store(self.store_path)
        self.journal = Journal(self.store_path)
        self.board = JobBoard(self.journal, driver, self._lock, self._changed)
        try:
            robot = sessions.summaries(self.store)  # a damaged store is refused here, unchanged
            if resume and robot:
                latest = robot[-1]["id"]
                try:
                    self.store.check_not_busy(latest)
                except StoreError as exc:  # another console drives it: start without a session
                    self.message = f"session {latest} was not resumed: {exc}"
                else:
                    self.open_session(latest)
        except BaseException:
            self.journal.close()
            self.store.close()
            raise

    def _changed(self, message: str | None = None) -> None:
        if message is not None:
            self.message = message
        self.version += 1

    # -- compatibility views of the board ---------------------------------------------------------
    @property
    def jobs(self) -> dict[str, Job]:
        return self.board.jobs

    @property
    def active(self) -> Job | None:
        return self.board.active

    # -- sessions ---------------------------------------------------------------------------------
    def sessions(self) -> list[dict[str, Any]]:
        """The store's robot sessions, newest last."""
        return sessions.summaries(self.store)

    def session_detail(self, sid: int) -> dict[str, Any]:
        """Robot session ``sid`` with its rollouts (rows as in the CSV export)."""
        return sessions.detail(self.store, check_id("session", sid))

    def create_session(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """Start a new session with ``params``: flat session parameters
        (:func:`knitcap.learn.config.session_params`; None or missing: the default, a drawn
        seed) and ``head``, a knitcap.head/1 document (None: the console's head)."""
        with self._lock:
            self._check_quiet()
            params = dict(params)
            head = sessions.head_of(params.pop("head", None), self.head, "session head")
            if head is None and self.require_head:
                raise KnitcapError(
                    "this robot needs a head model: start the console with --head HEAD.json or "
                    "give a head file in the set-up"
                )
            head = head if head is not None else standard_head()
            session = sessions.create(
                self.store, self.driver, params, head=head, duration=self.duration, samples=self.samples
            )
            self._attach(session, head)
            self.message = f"session {session.id} started"
            return self.state()

    def open_session(self, sid: int) -> dict[str, Any]:
        """Resume (or look at) stored session ``sid``."""
        sid = check_id("session", sid)
        with self._lock:
            self._check_quiet()
            fallback = self.head if self.head is not None or self.require_head else standard_head()
            session, head = sessions.resume(self.store, sid, self.driver, fallback)
            if head is None:
                raise ConsoleConflict(
                    f"session {sid} has no head model: start the console with --head HEAD.json"
                )
            previous = (self.session, self.session_head)
            try:
                self._attach(session, head)
            except BaseException:  # a journal that cannot be replayed: back to where it stood
                self.session = None
                if previous[0] is not None:
                    self._attach(*previous)
                raise
            self.message = f"session {sid} resumed"
            if session.replay_note is not None:
                self.message += f"; {session.replay_note}"
            return self.state()

    def _attach(self, session: Any, head: HeadModel | None) -> None:
        if self.session is not None and self.session.id != session.id:
            self.store.release(self.session.id)  # another console may now drive the one left
        self.session = session
        self.session_head = head
        self.evaluation = None
        self._traj_cache = {}
        self.board.reset(session.id)
        self._reload_jobs()
        last = sessions.read(
            self.store,
            f"session {session.id}'s evaluations in the console journal",
            lambda: evaluation_mode.last(self.journal, session.id),
        )
        if last is not None:
            self._show_evaluation(last)
        self._changed()

    def _check_quiet(self) -> None:
        moving = self.board.moving()
        if moving is not None:
            raise ConsoleConflict(f"{moving.key} is moving; stop it first")

    def _open(self) -> Any:
        if self.session is None:
            raise ConsoleConflict("no session is open")
        return self.session

    # -- jobs -------------------------------------------------------------------------------------
    def _reload_jobs(self) -> None:
        """The jobs of the current batch (the learning queue) from the session."""
        self.board.set_batch(sessions.batch_jobs(self.session))

    def queue(self) -> list[dict[str, Any]]:
        """The current generation's rollouts: labelled ones of the generation, then the pending ones."""
        with self._lock:
            return views.queue(self)

    def job(self, key: str) -> Job:
        """The job ``key`` (``rollout:<id>`` or ``trial:<evaluation>:<n>``); a labelled rollout of
        the open session that is no longer in the batch is looked up in the store."""
        kind, _, rest = key.partition(":")
        job = self.board.jobs.get(key)
        if job is not None:
            return job
        if kind == "trial":
            eid, _, n = rest.partition(":")
            raise NotFound(f"no trial {n} of evaluation {eid} is open")
        if kind != "rollout" or not rest.isdigit():
            raise NotFound(f"no job {key!r}")
        rid = check_id("rollout", int(rest))
        if self.session is None:
            raise NotFound(f"rollout {rid} is not in an open session")
        return sessions.labelled_rollout(self.store, self.session.id, rid)

    def trajectory_of(self, controls: Any) -> DualArmTrajectory:
        """The trajectory of control points on the session's head (eqs. 2 to 4)."""
        head = self.session_head
        if head is None:
            raise ConsoleConflict("the open session has no head model")
        return DualArmTrajectory.from_policy(
            head.ellipsoid,
            Policy(controls),
            duration=self.duration,
            samples=self.samples,
            frame_id=head.frame_id,
        )

    def trajectory(self, job: Job) -> DualArmTrajectory:
        """The trajectory of a job on the session's head (eqs. 2 to 4), cached per job."""
        traj = self._traj_cache.get(job.key)
        if traj is None:
            traj = self._traj_cache[job.key] = self.trajectory_of(job.controls)
        return traj

    # -- the operator's presses -------------------------------------------------------------------
    def run(self, key: str) -> dict[str, Any]:
        """Move to the start pose and execute job ``key`` (in the background); idempotent."""
        with self._lock:
            self._open()
            job = self.job(key)
            if job.kind == "rollout" and self.evaluation is not None and not self.evaluation.closed:
                if job.phase not in ("preparing", "running", "executed", "labelled"):
                    raise ConsoleConflict("an evaluation is open; close it to go on learning")
            self.board.run(job, self.trajectory(job))
            return self.state()

    def stop(self, key: str | None = None) -> dict[str, Any]:
        """STOP: whatever moves (``key`` None: the robot stops first of all, before any lock) or
        job ``key``, which must be moving (:meth:`JobBoard.check_stop`); theta at the press is kept."""
        if key is None:
            pressed = self.board.pressed()
            theta = self.driver.stop()
            with self._lock:
                self.board.record_stop(theta, pressed)
                return self.state()
        with self._lock:
            job = self.job(key)
            if self.board.check_stop(job):
                self.board.record_stop(self.driver.stop())
            return self.state()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Wait until no job is moving (for tests and shutdown); True when idle."""
        return self.board.wait_idle(timeout)

    def label(self, key: str, label: str) -> dict[str, Any]:
        """Label the executed job ``key``; idempotent for the same label."""
        with self._lock:
            s = self._open()
            job = self.job(key)
            before = s.generation

            def report(j: Job, outcome: Outcome) -> float:
                if j.kind == "rollout":
                    return s.report(j.rollout_id, outcome, started_at=j.started_at)
                return objective(outcome, s.config.c_contact)

            if not self.board.label(job, label, self.driver.name, report):
                return self.state()
            if job.kind == "rollout":
                self._reload_jobs()
                if s.finished:
                    msg = (
                        f"learning stopped ({s.stop_reason}) after {s.n_rollouts} rollouts: "
                        "run the evaluation"
                    )
                elif s.generation > before:
                    msg = f"generation {before + 1} finished"
                else:
                    msg = f"rollout {job.rollout_id} labelled {label}"
            else:
                msg = f"trial {job.trial} labelled {label}"
            self._changed(msg)
            return self.state()

    def retry(self, key: str) -> dict[str, Any]:
        """Discard the execution of an unlabelled job (a STOP by mistake); it goes back to the queue."""
        with self._lock:
            self._open()
            self.board.retry(self.job(key))
            return self.state()

    # -- evaluation -------------------------------------------------------------------------------
    def start_evaluation(self, trials: int = EVALUATION_TRIALS, policy: str = "mean") -> dict[str, Any]:
        """Evaluation mode: run the optimized policy (the optimizer's mean, or the best rollout's
        policy) ``trials`` times and tally the labels (§VII-C)."""
        trials = evaluation_mode.check_trials(trials)
        policy = evaluation_mode.check_policy(policy)
        with self._lock:
            s = self._open()
            busy = self.board.busy()
            if busy is not None:
                raise ConsoleConflict(f"{busy.key} is {busy.phase}; finish it first")
            if self.evaluation is not None and not self.evaluation.closed:
                return self.state()
            ev = evaluation_mode.start(
                self.journal, s.id, trials, policy, evaluation_mode.controls_of(s, policy)
            )
            self._show_evaluation(ev)
            self._changed(f"evaluation {ev.id}: run the {policy} policy {trials} times")
            return self.state()

    def _show_evaluation(self, ev: Evaluation) -> None:
        self.evaluation = ev
        self.board.set_trials(ev.jobs(int(self.session.config.seed)))

    def close_evaluation(self, eid: int | None = None) -> dict[str, Any]:
        """Leave evaluation mode (its trials stay in the journal). With ``eid``, that evaluation
        must exist (:class:`NotFound`); closing a closed one changes nothing."""
        with self._lock:
            if eid is not None:
                self.evaluation_summary(check_id("evaluation", eid))
            ev = self.evaluation
            if ev is None or ev.closed or (eid is not None and ev.id != eid):
                return self.state()
            moving = self.board.moving()
            if moving is not None and moving.kind == "trial":
                raise ConsoleConflict(f"{moving.key} is moving; stop it first")
            evaluation_mode.close(self.journal, self.session.id, ev)
            a = self.board.active
            if a is not None and a.kind == "trial":
                self.board.active = None
            self._changed()
            return self.state()

    def evaluation_summary(self, n: int | None = None) -> dict[str, Any] | None:
        """The tally of evaluation ``n`` (default: the open or last one)."""
        with self._lock:
            ev = self.evaluation
            if n is None or (ev is not None and ev.id == n):
                return views.evaluation(self)
            n = check_id("evaluation", n)
            if self.session is None:
                raise NotFound(f"no evaluation {n}: no session is open")
            return evaluation_mode.stored_summary(self.journal, self.session.id, n)

    def trial_key(self, eid: int, n: int) -> str:
        """The job key of trial ``n`` of evaluation ``eid`` (ids checked: :class:`NotFound`)."""
        return trial_key(check_id("evaluation", eid), check_id("trial", n, evaluation_mode.TRIALS_MAX))

    def rollout_key(self, rid: int) -> str:
        """The job key of rollout ``rid`` (id checked: :class:`NotFound`)."""
        return rollout_key(check_id("rollout", rid))

    # -- state ------------------------------------------------------------------------------------
    def next_job(self) -> Job | None:
        """The job the operator runs next: an open evaluation's next trial, else the queue's first."""
        with self._lock:
            return views.next_job(self)

    def phase(self) -> str:
        with self._lock:
            return views.phase(self)

    def state(self) -> dict[str, Any]:
        """Everything the page shows, as JSON (:func:`knitcap.console.views.state`)."""
        with self._lock:
            return views.state(self)

    def figure_data(self) -> dict[str, Any]:
        """A snapshot of what the figures draw (taken under the lock, drawn outside it)."""
        with self._lock:
            return views.figure_data(self)

    # -- export -----------------------------------------------------------------------------------
    def export(self) -> dict[str, Any]:
        """Write the open session's files into ``out/session-<id>/``
        (:mod:`knitcap.console.export`); returns the folder and the files written (relative to ``out``)."""
        with self._lock:
            s = self._open()
            folder = self.out / f"session-{int(s.id)}"
            export_files.write_session(self, folder)
            data = views.figure_data(self)
        export_files.write_figures(data, folder)
        files = export_files.files_in(folder, self.out)
        with self._lock:
            self._changed(f"exported {len(files)} files to {folder}")
        return {"folder": str(folder), "files": files}

    def close(self) -> None:
        """Stop the robot, wait for the job thread, close the store."""
        self.driver.stop()
        self.wait_idle(10.0)
        self.driver.close()
        self.journal.close()
        self.store.close()
