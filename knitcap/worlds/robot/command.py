"""The ``command`` driver: a user's program executes each trajectory.

For every rollout the driver writes the trajectory to a file in its folder (``fmt``: the
``knitcap.trajectory/1`` JSON by default, or ``ros``, ``csv``, ``npz``; see
:mod:`knitcap.policy.export`) and runs ``command`` (split like a shell would, never through a
shell) with ``{trajectory}`` replaced by the file's path, or the path appended when the command has
no ``{trajectory}``. The environment holds ``KNITCAP_TRAJECTORY`` (the path) and ``KNITCAP_SEED``.

The program reports its progress on standard output, one line at a time:

* ``theta 1.234``: the current theta (rad); ``time 3.2``: the time on the trajectory's clock (s),
  converted to theta; ``{"theta": 1.234}`` as JSON also works;
* ``slip 1.5``: the program noticed a slip at theta (an event; the operator still decides);
* ``done``: the path ended (a zero exit code also means the path ended);
* anything else is kept as an ``info`` event (the last 20 lines).

STOP sends ``stop_signal`` (SIGINT) to the program's process group, then SIGKILL after
``kill_after`` seconds. A program that outlives ``timeout`` seconds (default: 5 times the path's
duration plus 30 s) is stopped the same way and the execution ends with an error.
"""

from __future__ import annotations

import json
import math
import os
import queue
import shlex
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.policy.export import FORMATS, save_trajectory
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.robot.driver import DriverBase, Execution, Progress

SUFFIX = {"json": ".json", "ros": ".ros.json", "csv": ".csv", "npz": ".npz"}
INFO_LINES = 20


def parse_progress(line: str, traj: DualArmTrajectory) -> tuple[str, float | None]:
    """One output line as (kind, theta): kind "theta", "slip", "done" or "info" (module docstring)."""
    text = line.strip()
    if not text:
        return "info", None
    if text.startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            return "info", None
        if isinstance(data, dict):
            if data.get("done"):
                return "done", None
            for key, kind in (("slip", "slip"), ("theta", "theta")):
                if isinstance(data.get(key), int | float) and math.isfinite(data[key]):
                    return kind, float(min(max(data[key], 0.0), math.pi))
            if isinstance(data.get("time"), int | float) and math.isfinite(data["time"]):
                return "theta", traj.theta_at(float(data["time"]))
        return "info", None
    word, _, rest = text.partition(" ")
    word = word.lower().rstrip(":")
    if word == "done":
        return "done", None
    if word in ("theta", "slip", "time", "t"):
        try:
            value = float(rest.split()[0])
        except (ValueError, IndexError):
            return "info", None
        if not math.isfinite(value):
            return "info", None
        if word in ("time", "t"):
            return "theta", traj.theta_at(value)
        return ("slip" if word == "slip" else "theta"), float(min(max(value, 0.0), math.pi))
    return "info", None


class CommandDriver(DriverBase):
    """Runs a program per rollout (module docstring)."""

    name = "command"

    def __init__(
        self,
        command: str,
        folder: str | Path,
        *,
        fmt: str = "json",
        ros_version: int = 2,
        stop_signal: int = signal.SIGINT,
        kill_after: float = 5.0,
        timeout: float | None = None,
    ) -> None:
        super().__init__()
        try:
            argv = shlex.split(command)
        except ValueError as exc:
            raise KnitcapError(f"--command cannot be split into words: {exc}") from None
        if not argv:
            raise KnitcapError("--command is empty")
        if fmt not in FORMATS:
            raise KnitcapError(f"trajectory format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        self.argv = argv
        self.command = command
        self.folder = Path(folder)
        self.fmt = fmt
        self.ros_version = ros_version
        self.stop_signal = stop_signal
        self.kill_after = float(kill_after)
        self.timeout = timeout
        self._proc: subprocess.Popen[str] | None = None
        self._count = 0
        self._seed: int | None = None
        self._file: Path | None = None

    def describe(self) -> dict[str, Any]:
        return {"driver": self.name, "command": self.command, "format": self.fmt}

    def prepare(self, traj: DualArmTrajectory, *, seed: int | None = None) -> None:
        """Write the trajectory file (the program itself moves to the start pose when it begins)."""
        self._begin_prepare()
        if self._stop.is_set():  # STOP pressed after Run, before this began
            self._set_state("stopped", "stopped before the start pose")
            return
        self._count += 1
        self._seed = seed
        path = self.folder / f"trajectory-{os.getpid()}-{self._count:05d}{SUFFIX[self.fmt]}"
        save_trajectory(traj, path, fmt=self.fmt, ros_version=self.ros_version)
        self._file = path
        self._set_state("stopped" if self._stop.is_set() else "ready")

    def _argv(self, path: Path) -> list[str]:
        if any("{trajectory}" in a for a in self.argv):
            return [a.replace("{trajectory}", str(path)) for a in self.argv]
        return [*self.argv, str(path)]

    def _halt(self) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, self.stop_signal)
        except (ProcessLookupError, PermissionError):
            return

        def reap() -> None:
            try:
                proc.wait(self.kill_after)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass

        threading.Thread(target=reap, daemon=True).start()

    def execute(self, traj: DualArmTrajectory, *, progress: Progress | None = None) -> Execution:
        """Run the program and follow its output until it exits or is stopped."""
        if self._state == "stopped" and self._stop.is_set():  # stopped before the path started
            return Execution(completed=False, stopped=True, theta_reached=0.0)
        if self._file is None:
            self.prepare(traj)
        path = self._file
        assert path is not None
        self._file = None
        if self._stop.is_set():
            self._set_state("stopped", "stopped before the path started")
            return Execution(completed=False, stopped=True, theta_reached=0.0)
        env = dict(
            os.environ,
            KNITCAP_TRAJECTORY=str(path),
            KNITCAP_SEED="" if self._seed is None else str(self._seed),
        )
        try:
            proc = subprocess.Popen(
                self._argv(path),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                stdin=subprocess.DEVNULL,
                text=True,
                env=env,
                start_new_session=True,
                bufsize=1,
            )
        except OSError as exc:
            self._begin()
            return self._finish(False, error=f"cannot run {self.argv[0]}: {exc.strerror or exc}")
        self._proc = proc
        self._begin()
        lines: queue.Queue[str | None] = queue.Queue()

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.put(line)
            lines.put(None)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        limit = self.timeout if self.timeout is not None else 5.0 * traj.duration + 30.0
        t0 = time.monotonic()
        done = False
        info: list[str] = []
        timed_out = False
        while True:
            try:
                line = lines.get(timeout=0.05)
            except queue.Empty:
                line = ""
                if time.monotonic() - t0 > limit and not timed_out:
                    timed_out = True
                    self._halt()
                if time.monotonic() - t0 > limit + self.kill_after + 5.0:
                    break
                continue
            if line is None:
                break
            kind, theta = parse_progress(line, traj)
            elapsed = time.monotonic() - t0
            if kind == "theta" and theta is not None and not self._stop.is_set():
                self._report(elapsed, theta, progress)
            elif kind == "slip":
                self._event("slip", theta, elapsed, "reported by the robot program")
            elif kind == "done":
                done = True
            elif line.strip():
                info.append(line.strip()[:200])
                info = info[-INFO_LINES:]
        try:
            code = proc.wait(self.kill_after + 5.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait(5.0)
        stderr = proc.stderr.read() if proc.stderr is not None else ""
        proc.stdout.close() if proc.stdout is not None else None
        proc.stderr.close() if proc.stderr is not None else None
        self._proc = None
        for text in info:
            self._event("info", None, None, text)
        details = {"exit_code": code, "trajectory_file": path.name}
        if self._stop.is_set():
            return self._finish(False, details)
        if timed_out:
            return self._finish(
                False, details, error=f"the program ran longer than {limit:.0f} s and was stopped"
            )
        if code != 0:
            last = stderr.strip().splitlines()[-1][:200] if stderr.strip() else ""
            return self._finish(
                False, details, error=f"the program exited with code {code}" + (f": {last}" if last else "")
            )
        if self._theta is None or self._theta < math.pi - 1e-6:
            self._report(
                time.monotonic() - t0, math.pi if done or code == 0 else float(self._theta or 0.0), progress
            )
        return self._finish(True, details)

    def close(self) -> None:
        super().close()
        self._halt()
