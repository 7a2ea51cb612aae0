"""The robot driver protocol: what the operator's console needs from a robot (paper §VII-C).

"The robot closed the hands and moved to the starting pose at the back of the styrofoam head ...
and the robot started to execute the corresponding trajectory ... If the cap slipped out of the
robot's hands, the experimenter immediately pressed a button to stop the execution."

A :class:`RobotDriver` does exactly these four things:

* ``prepare(traj, seed=None)``: move to the trajectory's start pose (blocks until there);
* ``execute(traj, progress=None)``: execute the trajectory, calling ``progress(time, theta)`` as it
  goes, and return an :class:`Execution` (blocks until the path ends or is stopped);
* ``stop()``: stop at once, from any thread; returns theta at the moment of the call (the
  operator's theta_fail), or None when nothing was moving;
* ``status()``: a :class:`DriverStatus` (state, current theta, events so far).

Optionally ``arm()`` (every :class:`DriverBase` has it): from that call on a stop() counts even
before prepare() has begun, so a STOP pressed right after Run is never lost.

:class:`DriverBase` holds the thread-safe bookkeeping the drivers share (state, the latest theta,
events, the stop flag); a driver implements the motion. The drivers are ``sim``
(:mod:`~knitcap.worlds.robot.sim`), ``ros`` (:mod:`~knitcap.worlds.robot.ros`) and ``command``
(:mod:`~knitcap.worlds.robot.command`); :data:`DRIVERS` names them.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from knitcap.errors import KnitcapError
from knitcap.policy.trajectory import DualArmTrajectory

#: States a driver reports: idle (nothing to do), preparing (moving to the start pose), ready (at
#: the start pose), running, stopped (by stop()), done (reached the end of the path), error.
STATES = ("idle", "preparing", "ready", "running", "stopped", "done", "error")
EVENT_KINDS = ("slip", "stop", "done", "error", "info")

Progress = Callable[[float, float], None]


@dataclass(frozen=True)
class DriverEvent:
    """Something that happened during an execution: a slip the robot (or the simulation) noticed, the
    operator's stop, the end of the path, an error, or a line of information. ``theta`` in radians,
    ``time`` in seconds on the trajectory's clock."""

    kind: str
    theta: float | None
    time: float | None
    message: str = ""

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise KnitcapError(
                f"driver event kind must be one of {', '.join(EVENT_KINDS)}, got {self.kind!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "theta": self.theta, "time": self.time, "message": self.message}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DriverEvent:
        return cls(str(data["kind"]), data.get("theta"), data.get("time"), str(data.get("message", "")))


@dataclass(frozen=True)
class DriverStatus:
    """A driver's state (one of :data:`STATES`), the latest theta and trajectory time, and the events
    of the current or last execution."""

    state: str
    theta: float | None = None
    time: float | None = None
    events: tuple[DriverEvent, ...] = ()
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "state": self.state,
            "theta": self.theta,
            "time": self.time,
            "events": [e.to_dict() for e in self.events],
            "message": self.message,
        }


@dataclass(frozen=True)
class Execution:
    """The result of :meth:`RobotDriver.execute`.

    ``completed``: the path was executed to its end; ``stopped``: stop() ended it; ``theta_reached``:
    the last theta reported; ``theta_stop``: theta at the moment of the stop (None without a stop);
    ``events``: what happened; ``details``: the driver's own measurements (JSON-serialisable; the sim
    driver puts its physics verdict under ``"simulated"``)."""

    completed: bool
    stopped: bool
    theta_reached: float
    theta_stop: float | None = None
    events: tuple[DriverEvent, ...] = ()
    wall_time: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "completed": self.completed,
            "stopped": self.stopped,
            "theta_reached": self.theta_reached,
            "theta_stop": self.theta_stop,
            "events": [e.to_dict() for e in self.events],
            "wall_time": self.wall_time,
            "details": self.details,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Execution:
        return cls(
            completed=bool(data["completed"]),
            stopped=bool(data["stopped"]),
            theta_reached=float(data["theta_reached"]),
            theta_stop=None if data.get("theta_stop") is None else float(data["theta_stop"]),
            events=tuple(DriverEvent.from_dict(e) for e in data.get("events", [])),
            wall_time=float(data.get("wall_time", 0.0)),
            details=dict(data.get("details") or {}),
        )


@runtime_checkable
class RobotDriver(Protocol):
    """A robot the console can drive (module docstring)."""

    name: str

    def prepare(self, traj: DualArmTrajectory, *, seed: int | None = None) -> None:
        """Move to the start pose of ``traj``; returns when there (or when stopped)."""
        ...

    def execute(self, traj: DualArmTrajectory, *, progress: Progress | None = None) -> Execution:
        """Execute ``traj``, reporting ``progress(time, theta)``; returns when it ends or is stopped."""
        ...

    def stop(self) -> float | None:
        """Stop at once (thread-safe); theta at this moment, or None if nothing was moving."""
        ...

    def status(self) -> DriverStatus:
        """The current state."""
        ...

    def describe(self) -> dict[str, Any]:
        """The driver's settings (JSON), stored with a session."""
        ...

    def close(self) -> None:
        """Release connections and processes."""
        ...


class DriverBase:
    """Bookkeeping shared by the drivers: a lock, the state, the latest (time, theta), the events and
    the stop flag. Subclasses call :meth:`_begin`, :meth:`_report`, :meth:`_event`, :meth:`_finish`,
    and may override :meth:`_halt` (make the robot stop) and :meth:`_theta_now`."""

    name = "base"

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._state = "idle"
        self._theta: float | None = None
        self._time: float | None = None
        self._events: list[DriverEvent] = []
        self._message = ""
        self._stop = threading.Event()
        self._theta_stop: float | None = None
        self._t0 = 0.0
        self._armed = False

    # -- for subclasses ---------------------------------------------------------------------------
    def _set_state(self, state: str, message: str = "") -> None:
        assert state in STATES
        with self._lock:
            self._state = state
            self._message = message

    def arm(self) -> None:
        """Get ready for a new rollout: from this call on a stop() counts, even one that comes
        before prepare() has begun (the console arms the driver when the operator presses Run)."""
        with self._lock:
            self._stop.clear()
            self._theta_stop = None
            self._events = []
            self._theta = None
            self._time = None
            self._armed = True
            self._set_state("preparing")

    def _begin_prepare(self) -> None:
        with self._lock:
            if not self._armed:
                self.arm()
            self._armed = False
            self._set_state("stopped" if self._stop.is_set() else "preparing")

    def _begin(self) -> None:
        with self._lock:
            if self._state != "ready":  # execute without prepare: a fresh record
                self._stop.clear()
                self._theta_stop = None
                self._events = []
            self._theta, self._time = 0.0, 0.0
            self._t0 = time.monotonic()
            self._set_state("running")

    def _report(self, t: float, theta: float, progress: Progress | None) -> None:
        with self._lock:
            self._time, self._theta = float(t), float(theta)
        if progress is not None:
            progress(float(t), float(theta))

    def _event(self, kind: str, theta: float | None, t: float | None, message: str = "") -> DriverEvent:
        ev = DriverEvent(kind, theta, t, message)
        with self._lock:
            self._events.append(ev)
        return ev

    def _finish(self, completed: bool, details: dict[str, Any] | None = None, error: str = "") -> Execution:
        with self._lock:
            stopped = self._stop.is_set() and self._theta_stop is not None
            if error:
                self._event("error", self._theta, self._time, error)
                self._set_state("error", error)
            elif stopped:
                self._set_state("stopped")
            else:
                if completed:
                    self._event("done", self._theta, self._time)
                self._set_state("done" if completed else "error", "" if completed else "the path ended early")
            return Execution(
                completed=bool(completed and not stopped),
                stopped=stopped,
                theta_reached=float(self._theta or 0.0),
                theta_stop=self._theta_stop if stopped else None,
                events=tuple(self._events),
                wall_time=round(time.monotonic() - self._t0, 4),
                details=dict(details or {}),
            )

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def _halt(self) -> None:
        """Make the robot stop (the driver's own way); called once by :meth:`stop`."""

    def _theta_now(self) -> float | None:
        """theta at this instant; by default the latest one reported."""
        return self._theta

    # -- the protocol -----------------------------------------------------------------------------
    def stop(self) -> float | None:
        """Stop at once. Returns theta at the moment of the call (None when not moving)."""
        return self._request_stop(None, "operator stop")

    def _request_stop(self, theta: float | None, message: str) -> float | None:
        """Stop; at ``theta`` if given (a driver stopping itself at a known angle), else at
        :meth:`_theta_now`."""
        with self._lock:
            if self._state not in ("preparing", "ready", "running"):
                return self._theta_stop
            if self._stop.is_set():
                return self._theta_stop
            if self._state == "running":
                theta = self._theta_now() if theta is None else theta
            else:
                theta = None
            self._theta_stop = None if theta is None else float(min(max(theta, 0.0), math.pi))
            self._stop.set()
            if self._theta_stop is not None:
                self._events.append(DriverEvent("stop", self._theta_stop, self._time, message))
        self._halt()
        return self._theta_stop

    def status(self) -> DriverStatus:
        with self._lock:
            theta = self._theta_now() if self._state == "running" else self._theta
            return DriverStatus(self._state, theta, self._time, tuple(self._events), self._message)

    def describe(self) -> dict[str, Any]:
        return {"driver": self.name}

    def close(self) -> None:
        self.stop()


def wait_or_stop(stop: threading.Event, seconds: float) -> bool:
    """Sleep ``seconds`` unless ``stop`` is set first; True if stopped."""
    return stop.wait(max(0.0, seconds))
