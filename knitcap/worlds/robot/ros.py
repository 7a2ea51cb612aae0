"""The ``ros`` driver: the robot behind rosbridge (ROS 1 or ROS 2), through roslibpy.

Topics (all configurable, :class:`RosTopics`; message type names ``pkg/Type`` for ROS 1 and
``pkg/msg/Type`` for ROS 2):

==========================  ===================================  ===================================
``trajectory``              trajectory_msgs/MultiDOFJointTrajectory  published: the rollout's trajectory
``left_poses``/``right_poses``  geometry_msgs/PoseArray          published with it, one per arm (RViz)
``prepare``                 geometry_msgs/PoseArray               published: the two start poses
                                                                   (left, right) to move to
``progress``                std_msgs/Float64                      subscribed: the current theta (rad)
``status``                  std_msgs/String                       subscribed: "ready", "running",
                                                                   "done", "stopped", "slip <theta>",
                                                                   "error <text>"
``stop``                    std_msgs/Empty                        published: stop at once
==========================  ===================================  ===================================

The messages are :func:`knitcap.policy.export.trajectory_to_ros` (joint names ``left_tool`` and
``right_tool``, one transform per hand and point, ``time_from_start``). ``prepare`` waits for the
status "ready" (``ready_timeout`` s; 0: do not wait); ``execute`` follows progress until the status
"done" (or a theta within 1e-3 of pi), "stopped" or "error", at most ``timeout`` s (default 5 times
the path's duration plus 30 s).
"""

from __future__ import annotations

import math
import threading
import time
import urllib.parse
from dataclasses import asdict, dataclass
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.policy.export import trajectory_to_ros
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.robot.driver import DriverBase, Execution, Progress


@dataclass(frozen=True)
class RosTopics:
    """The topic names of the ros driver (module docstring)."""

    trajectory: str = "/knitcap/trajectory"
    left_poses: str = "/knitcap/left_poses"
    right_poses: str = "/knitcap/right_poses"
    prepare: str = "/knitcap/prepare"
    progress: str = "/knitcap/progress"
    status: str = "/knitcap/status"
    stop: str = "/knitcap/stop"

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not value or not value.startswith("/") or any(c.isspace() for c in value):
                raise KnitcapError(
                    f"ROS topic {name} must be an absolute name like /knitcap/{name}, got {value!r}"
                )


def parse_url(url: str) -> tuple[str, int, bool]:
    """(host, port, secure) of a rosbridge URL ``ws://host:port``."""
    u = urllib.parse.urlparse(url)
    if u.scheme not in ("ws", "wss") or not u.hostname:
        raise KnitcapError(f"--rosbridge must be a URL like ws://127.0.0.1:9090, got {url!r}")
    try:
        port = u.port or (443 if u.scheme == "wss" else 9090)
    except ValueError:
        raise KnitcapError(f"--rosbridge has a bad port: {url!r}") from None
    return u.hostname, port, u.scheme == "wss"


def message_type(name: str, ros_version: int) -> str:
    """``pkg/Type`` (ROS 1) or ``pkg/msg/Type`` (ROS 2)."""
    pkg, _, typ = name.partition("/")
    return f"{pkg}/{typ}" if ros_version == 1 else f"{pkg}/msg/{typ}"


class RosDriver(DriverBase):
    """The robot over rosbridge (module docstring). Connects on first use."""

    name = "ros"

    def __init__(
        self,
        url: str = "ws://127.0.0.1:9090",
        *,
        ros_version: int = 2,
        topics: RosTopics | None = None,
        transport: str = "asyncio",
        connect_timeout: float = 10.0,
        ready_timeout: float = 60.0,
        timeout: float | None = None,
    ) -> None:
        super().__init__()
        if ros_version not in (1, 2):
            raise KnitcapError(f"--ros-version must be 1 or 2, got {ros_version}")
        self.url = url
        self.host, self.port, self.secure = parse_url(url)
        self.ros_version = ros_version
        self.topics = topics or RosTopics()
        self.transport = transport
        self.connect_timeout = float(connect_timeout)
        self.ready_timeout = float(ready_timeout)
        self.timeout = timeout
        self._ros: Any = None
        self._pub: dict[str, Any] = {}
        self._status_text = ""
        self._status_event = threading.Event()
        self._done = threading.Event()
        self._ready = threading.Event()
        self._traj: DualArmTrajectory | None = None
        self._progress_cb: Progress | None = None
        self._running = False

    def describe(self) -> dict[str, Any]:
        return {
            "driver": self.name,
            "rosbridge": self.url,
            "ros_version": self.ros_version,
            "topics": asdict(self.topics),
        }

    # -- connection -------------------------------------------------------------------------------
    def _connect(self) -> None:
        if self._ros is not None and self._ros.is_connected:
            return
        import roslibpy

        try:
            ros = roslibpy.Ros(
                host=self.host, port=self.port, is_secure=self.secure, transport=self.transport
            )
            ros.run(timeout=self.connect_timeout)
        except Exception as exc:
            raise KnitcapError(
                f"cannot connect to rosbridge at {self.url}: {exc or type(exc).__name__}"
            ) from None
        t = self.topics
        v = self.ros_version
        self._pub = {
            "trajectory": roslibpy.Topic(
                ros, t.trajectory, message_type("trajectory_msgs/MultiDOFJointTrajectory", v)
            ),
            "left_poses": roslibpy.Topic(ros, t.left_poses, message_type("geometry_msgs/PoseArray", v)),
            "right_poses": roslibpy.Topic(ros, t.right_poses, message_type("geometry_msgs/PoseArray", v)),
            "prepare": roslibpy.Topic(ros, t.prepare, message_type("geometry_msgs/PoseArray", v)),
            "stop": roslibpy.Topic(ros, t.stop, message_type("std_msgs/Empty", v)),
        }
        for topic in self._pub.values():
            topic.advertise()
        progress = roslibpy.Topic(ros, t.progress, message_type("std_msgs/Float64", v))
        status = roslibpy.Topic(ros, t.status, message_type("std_msgs/String", v))
        progress.subscribe(self._on_progress)
        status.subscribe(self._on_status)
        self._subs = [progress, status]
        self._ros = ros

    def _publish(self, name: str, msg: dict[str, Any]) -> None:
        import roslibpy

        self._pub[name].publish(roslibpy.Message(msg))

    # -- callbacks (rosbridge's thread) -----------------------------------------------------------
    def _on_progress(self, msg: dict[str, Any]) -> None:
        theta = msg.get("data")
        traj = self._traj
        if (
            not self._running
            or traj is None
            or not isinstance(theta, int | float)
            or not math.isfinite(theta)
        ):
            return
        theta = float(min(max(theta, 0.0), math.pi))
        self._report(time.monotonic() - self._t0, theta, self._progress_cb)
        if theta >= math.pi - 1e-3:
            self._done.set()

    def _on_status(self, msg: dict[str, Any]) -> None:
        text = str(msg.get("data", "")).strip()
        word, _, rest = text.partition(" ")
        word = word.lower()
        self._status_text = text
        if word == "ready":
            self._ready.set()
        elif word in ("done", "stopped", "error", "aborted"):
            self._done.set()
        elif word == "slip" and self._running:
            try:
                theta = float(rest.split()[0])
            except (ValueError, IndexError):
                theta = self._theta
            self._event("slip", theta, time.monotonic() - self._t0, "reported by the robot")

    # -- the protocol -----------------------------------------------------------------------------
    def prepare(self, traj: DualArmTrajectory, *, seed: int | None = None) -> None:
        """Publish the start poses and wait for the robot's "ready"."""
        self._begin_prepare()
        if self._stop.is_set():  # STOP pressed after Run, before this began
            self._set_state("stopped", "stopped before the start pose")
            return
        self._connect()
        ros = trajectory_to_ros(traj, self.ros_version)
        start = {
            "header": ros["pose_arrays"]["left"]["header"],
            "poses": [ros["pose_arrays"]["left"]["poses"][0], ros["pose_arrays"]["right"]["poses"][0]],
        }
        self._ready.clear()
        self._publish("prepare", start)
        if self.ready_timeout > 0:
            t_end = time.monotonic() + self.ready_timeout
            while not self._ready.is_set():
                if self._stop.is_set():
                    self._set_state("stopped", "stopped while moving to the start pose")
                    return
                if time.monotonic() > t_end:
                    raise KnitcapError(
                        f"the robot did not report ready on {self.topics.status} within "
                        f"{self.ready_timeout:.0f} s"
                    )
                self._ready.wait(0.05)
        self._traj = traj
        self._set_state("stopped" if self._stop.is_set() else "ready")

    def execute(self, traj: DualArmTrajectory, *, progress: Progress | None = None) -> Execution:
        """Publish the trajectory and its pose arrays, then follow the progress topic."""
        self._connect()
        if self._stop.is_set():
            self._set_state("stopped", "stopped before the path started")
            return Execution(completed=False, stopped=True, theta_reached=0.0)
        ros = trajectory_to_ros(traj, self.ros_version)
        self._traj = traj
        self._progress_cb = progress
        self._done.clear()
        self._status_text = ""
        self._begin()
        self._running = True
        try:
            self._publish("left_poses", ros["pose_arrays"]["left"])
            self._publish("right_poses", ros["pose_arrays"]["right"])
            self._publish("trajectory", ros["multi_dof_joint_trajectory"])
            limit = self.timeout if self.timeout is not None else 5.0 * traj.duration + 30.0
            t_end = time.monotonic() + limit
            while not self._done.wait(0.02):
                if self._stop.is_set() and time.monotonic() > self._stop_time + 2.0:
                    break  # the robot did not confirm the stop in 2 s: it was sent; stop waiting
                if time.monotonic() > t_end:
                    self._publish("stop", {})
                    return self._finish(
                        False,
                        {"status": self._status_text},
                        error=f"no end of the path within {limit:.0f} s; stop sent",
                    )
        finally:
            self._running = False
        word = self._status_text.split(" ", 1)[0].lower()
        details = {"status": self._status_text}
        if self._stop.is_set():
            return self._finish(False, details)
        if word in ("error", "aborted"):
            return self._finish(False, details, error=f"the robot reported: {self._status_text}")
        if word == "stopped":
            return self._finish(False, details, error="the robot stopped by itself")
        if self._theta is None or self._theta < math.pi - 1e-3:
            self._report(time.monotonic() - self._t0, math.pi, progress)
        return self._finish(True, details)

    _stop_time = 0.0

    def _halt(self) -> None:
        self._stop_time = time.monotonic()
        if self._ros is not None and self._ros.is_connected:
            self._publish("stop", {})

    def close(self) -> None:
        super().close()
        ros, self._ros = self._ros, None
        if ros is not None:
            try:
                for topic in getattr(self, "_subs", []):
                    topic.unsubscribe()
                for topic in self._pub.values():
                    topic.unadvertise()
                ros.terminate()
            except Exception:  # closing a dead connection: nothing left to release
                pass
