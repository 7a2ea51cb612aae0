"""The ros driver against a small fake rosbridge (rosbridge v2 JSON over a local websocket).

The fake speaks the part of the protocol roslibpy uses (advertise, unadvertise, publish,
subscribe, unsubscribe) and plays a robot: a PoseArray on the prepare topic is answered with the
status "ready", a trajectory with progress (std_msgs/Float64 theta) and then "done", a message on
the stop topic with "stopped".
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from typing import Any

import numpy as np
import pytest

pytest.importorskip("roslibpy")
pytest.importorskip("websockets")

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.world import default_head
from knitcap.worlds.robot.ros import RosDriver, RosTopics, message_type


class FakeRosbridge:
    """A rosbridge server on 127.0.0.1 with a fake robot behind it (module docstring)."""

    def __init__(self, steps: int = 30, step_time: float = 0.02, slip_at: float | None = None) -> None:
        self.steps, self.step_time, self.slip_at = steps, step_time, slip_at
        self.received: list[dict[str, Any]] = []
        self.advertised: dict[str, str] = {}
        self.subscribed: dict[str, str] = {}
        self._clients: set[Any] = set()
        self._motion: asyncio.Task[None] | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self.port = 0

    def __enter__(self) -> FakeRosbridge:
        self._thread.start()
        assert self._ready.wait(10), "the fake rosbridge did not start"
        return self

    def __exit__(self, *exc: object) -> None:
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)

    def _serve(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(self._handle, "127.0.0.1", 0, close_timeout=0.5) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            try:
                await asyncio.wait_for(self._stop.wait(), 120)  # bounded: a test never runs that long
            finally:
                for ws in list(self._clients):  # the client is gone: no closing handshake to wait for
                    ws.transport.abort()

    async def _send(self, topic: str, msg: dict[str, Any]) -> None:
        text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for ws in list(self._clients):
            if topic in self.subscribed:
                await ws.send(text)

    async def _move(self) -> None:
        for k in range(1, self.steps + 1):
            theta = math.pi * k / self.steps
            await asyncio.sleep(self.step_time)
            await self._send("/knitcap/progress", {"data": theta})
            if self.slip_at is not None and theta - math.pi / self.steps < self.slip_at <= theta:
                await self._send("/knitcap/status", {"data": f"slip {self.slip_at}"})
        await self._send("/knitcap/status", {"data": "done"})

    async def _handle(self, ws: Any) -> None:
        self._clients.add(ws)
        try:
            async for text in ws:
                msg = json.loads(text)
                op = msg.get("op")
                if op == "advertise":
                    self.advertised[msg["topic"]] = msg["type"]
                elif op == "subscribe":
                    self.subscribed[msg["topic"]] = msg.get("type", "")
                elif op == "publish":
                    self.received.append(msg)
                    topic = msg["topic"]
                    if topic == "/knitcap/prepare":
                        await asyncio.sleep(0.05)
                        await self._send("/knitcap/status", {"data": "ready"})
                    elif topic == "/knitcap/trajectory":
                        self._motion = asyncio.create_task(self._move())
                    elif topic == "/knitcap/stop":
                        if self._motion is not None and not self._motion.done():
                            self._motion.cancel()
                        await self._send("/knitcap/status", {"data": "stopped"})
        finally:
            self._clients.discard(ws)


def trajectory() -> DualArmTrajectory:
    head = default_head()
    return DualArmTrajectory.from_policy(head.ellipsoid, Policy(np.full(6, 1.1)), duration=1.0, samples=20)


def test_ros_driver_publishes_follows_progress_and_finishes() -> None:
    with FakeRosbridge(slip_at=1.0) as bridge:
        drv = RosDriver(f"ws://127.0.0.1:{bridge.port}", ros_version=2, ready_timeout=5, timeout=20)
        traj = trajectory()
        drv.prepare(traj)
        assert drv.status().state == "ready"
        seen: list[float] = []
        ex = drv.execute(traj, progress=lambda t, th: seen.append(th))
        drv.close()
    assert ex.completed and not ex.stopped and ex.theta_reached == pytest.approx(math.pi)
    assert len(seen) >= 20 and seen == sorted(seen)
    assert [e.kind for e in ex.events] == ["slip", "done"] and ex.events[0].theta == pytest.approx(1.0)
    assert bridge.advertised["/knitcap/trajectory"] == "trajectory_msgs/msg/MultiDOFJointTrajectory"
    assert bridge.advertised["/knitcap/left_poses"] == "geometry_msgs/msg/PoseArray"
    assert bridge.subscribed["/knitcap/progress"] == "std_msgs/msg/Float64"
    topics = [m["topic"] for m in bridge.received]
    assert topics == [
        "/knitcap/prepare",
        "/knitcap/left_poses",
        "/knitcap/right_poses",
        "/knitcap/trajectory",
    ]
    msg = bridge.received[3]["msg"]
    assert msg["joint_names"] == ["left_tool", "right_tool"] and len(msg["points"]) == 20
    assert msg["points"][-1]["time_from_start"] == {"sec": 1, "nanosec": 0}
    assert len(bridge.received[1]["msg"]["poses"]) == 20
    assert len(bridge.received[0]["msg"]["poses"]) == 2


def test_ros_driver_stop_publishes_stop_and_keeps_theta() -> None:
    with FakeRosbridge(steps=200, step_time=0.02) as bridge:
        drv = RosDriver(f"ws://127.0.0.1:{bridge.port}", ros_version=1, ready_timeout=5, timeout=20)
        traj = trajectory()
        drv.prepare(traj)
        result: list[Any] = []
        th = threading.Thread(target=lambda: result.append(drv.execute(traj)))
        th.start()
        deadline = time.monotonic() + 10
        while (drv.status().theta or 0.0) < 0.5 and time.monotonic() < deadline:
            time.sleep(0.01)
        theta = drv.stop()
        th.join(10)
        drv.close()
    ex = result[0]
    assert ex.stopped and not ex.completed and ex.theta_stop == pytest.approx(theta)
    assert 0.5 <= ex.theta_stop < math.pi
    assert "/knitcap/stop" in [m["topic"] for m in bridge.received]
    assert bridge.advertised["/knitcap/trajectory"] == "trajectory_msgs/MultiDOFJointTrajectory"
    ros1 = next(m for m in bridge.received if m["topic"] == "/knitcap/trajectory")["msg"]
    assert "secs" in ros1["points"][0]["time_from_start"]


def test_ros_settings_are_checked() -> None:
    with pytest.raises(KnitcapError, match="rosbridge"):
        RosDriver("http://127.0.0.1:9090")
    with pytest.raises(KnitcapError, match="absolute"):
        RosTopics(progress="progress")
    assert message_type("std_msgs/Float64", 1) == "std_msgs/Float64"
    drv = RosDriver("ws://127.0.0.1:1", connect_timeout=1.0)
    with pytest.raises(KnitcapError, match="cannot connect"):
        drv.prepare(trajectory())
