"""The command driver against a small Python robot program."""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.world import default_head
from knitcap.worlds.robot.command import CommandDriver, parse_progress

ROBOT = """
import json, math, os, signal, sys, time
path = sys.argv[1]
doc = json.load(open(path))
assert doc["schema"] == "knitcap.trajectory/1" and os.environ["KNITCAP_TRAJECTORY"] == path
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 20
slip = float(sys.argv[3]) if len(sys.argv) > 3 else None
def stop(signum, frame):
    print("stopping on signal", signum, flush=True)
    sys.exit(130)
signal.signal(signal.SIGINT, stop)
print("robot: moving to the start pose", flush=True)
for k in range(1, steps + 1):
    theta = math.pi * k / steps
    time.sleep(0.01)
    print(f"theta {theta}", flush=True)
    if slip is not None and abs(theta - slip) < math.pi / steps / 2:
        print(json.dumps({"slip": slip}), flush=True)
print("done", flush=True)
"""


def traj() -> DualArmTrajectory:
    head = default_head()
    return DualArmTrajectory.from_policy(head.ellipsoid, Policy(np.full(6, 1.1)), duration=2.0, samples=20)


@pytest.fixture
def robot(tmp_path: Path) -> Path:
    path = tmp_path / "robot.py"
    path.write_text(ROBOT)
    return path


def test_command_driver_runs_the_program_and_reads_progress(tmp_path: Path, robot: Path) -> None:
    drv = CommandDriver(f"{sys.executable} {robot} {{trajectory}} 20 {math.pi / 2}", tmp_path / "traj")
    t = traj()
    drv.prepare(t, seed=5)
    seen: list[float] = []
    ex = drv.execute(t, progress=lambda _, th: seen.append(th))
    assert ex.completed and not ex.stopped and ex.details["exit_code"] == 0
    assert seen[-1] == pytest.approx(math.pi) and seen == sorted(seen) and len(seen) == 20
    kinds = [e.kind for e in ex.events]
    assert kinds.count("slip") == 1 and kinds[-1] == "done" and "info" in kinds
    assert next(e for e in ex.events if e.kind == "slip").theta == pytest.approx(math.pi / 2)
    files = list((tmp_path / "traj").iterdir())
    assert len(files) == 1 and json.loads(files[0].read_text())["schema"] == "knitcap.trajectory/1"
    drv.close()


def test_command_driver_stops_the_program_by_signal(tmp_path: Path, robot: Path) -> None:
    drv = CommandDriver(f"{sys.executable} {robot} {{trajectory}} 1000", tmp_path / "traj")
    t = traj()
    drv.prepare(t)
    result: list[Any] = []
    th = threading.Thread(target=lambda: result.append(drv.execute(t)))
    th.start()
    deadline = time.monotonic() + 10
    while (drv.status().theta or 0.0) < 0.2 and time.monotonic() < deadline:
        time.sleep(0.005)
    t0 = time.monotonic()
    theta = drv.stop()
    th.join(10)
    assert time.monotonic() - t0 < 3.0
    ex = result[0]
    assert ex.stopped and ex.theta_stop == pytest.approx(theta) and 0.2 <= theta < math.pi
    assert ex.details["exit_code"] == 130
    drv.close()


def test_command_driver_reports_a_failing_program(tmp_path: Path) -> None:
    drv = CommandDriver(
        f"{sys.executable} -c \"import sys; print('theta 0.5'); sys.exit('arm fault')\"", tmp_path / "traj"
    )
    t = traj()
    drv.prepare(t)
    ex = drv.execute(t)
    assert not ex.completed and not ex.stopped and ex.theta_reached == pytest.approx(0.5)
    assert ex.events[-1].kind == "error" and "arm fault" in ex.events[-1].message
    assert drv.status().state == "error"
    with pytest.raises(KnitcapError, match="empty"):
        CommandDriver("  ", tmp_path)


def test_progress_lines() -> None:
    t = traj()
    assert parse_progress("theta 1.5", t) == ("theta", 1.5)
    assert parse_progress("time 1.0", t)[1] == pytest.approx(math.pi / 2)
    assert parse_progress('{"theta": 9}', t) == ("theta", math.pi)
    assert parse_progress("slip 0.7", t) == ("slip", 0.7)
    assert parse_progress("done", t) == ("done", None)
    assert parse_progress("theta nan", t) == ("info", None)
    assert parse_progress("hello", t) == ("info", None)
