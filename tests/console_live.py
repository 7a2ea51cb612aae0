"""A live console for the tests: ``knitcap console`` in a subprocess on a free loopback port.

The sim driver runs the toy world of §VI (fast, the same driver interface as the cloth world).
``LiveConsole`` starts it, waits until it listens, speaks to it like the operator's page does
(httpx, with ``X-Knitcap-Request: 1``), reads its journal from the store read-only, counts the
requests in its access log (``--access-log``: the probes and their status codes) and stops it.
"""

from __future__ import annotations

import collections
import os
import re
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

WRITE = {"X-Knitcap-Request": "1"}
CHROMIUM = "/usr/bin/chromium"
"""Debian's chromium, which the browser tests drive through Playwright."""
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ACCESS = re.compile(r'"(?P<method>[A-Z]+) (?P<path>\S+) HTTP/[\d.]+" (?P<status>\d{3})')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def console_cmd(db: Path, port: int, *extra: str, speed: float = 2.0, duration: float = 3.0) -> list[str]:
    return [
        sys.executable,
        "-m",
        "knitcap",
        "console",
        "--db",
        str(db),
        "--driver",
        "sim",
        "--sim-world",
        "toy",
        "--speed",
        str(speed),
        "--duration",
        str(duration),
        "--port",
        str(port),
        *extra,
    ]


class LiveConsole:
    """``knitcap console`` in a subprocess (module docstring); its stderr goes to ``log``."""

    def __init__(
        self, db: Path, *extra: str, speed: float = 2.0, duration: float = 3.0, port: int | None = None
    ):
        self.db = db
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = db.with_name(db.stem + f"-console-{self.port}.log")
        self._fh = self.log.open("ab")
        cmd = console_cmd(db, self.port, "--access-log", *extra, speed=speed, duration=duration)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self._fh, env=dict(os.environ))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"the console exited: {self.log.read_text()}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                time.sleep(0.1)
        else:
            self.proc.kill()
            raise AssertionError("the console did not start listening within 60 s")
        self.client = httpx.Client(base_url=self.url, headers=WRITE, timeout=30)

    def state(self) -> dict[str, Any]:
        return self.client.get("/api/state").json()

    def wait_phase(self, *phases: str, timeout: float = 30.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        st = self.state()
        while st["phase"] not in phases:
            if time.monotonic() > deadline:
                raise AssertionError(f"phase {st['phase']} is not one of {phases}")
            time.sleep(0.02)
            st = self.state()
        return st

    def events(self) -> list[tuple[str, str, str]]:
        """(job, kind, data) of every journal event, read from the store read-only."""
        con = sqlite3.connect(f"file:{self.db}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "console_events" not in tables:
                return []
            return [tuple(r) for r in con.execute("SELECT job, kind, data FROM console_events ORDER BY id")]
        finally:
            con.close()

    def requests(self) -> list[tuple[str, str, int]]:
        """(method, path, status) of every request in the access log so far."""
        self._fh.flush()
        out = []
        for line in self.log.read_text(errors="replace").splitlines():
            m = ACCESS.search(line)
            if m:
                out.append((m["method"], m["path"], int(m["status"])))
        return out

    def status_counts(self) -> collections.Counter[int]:
        return collections.Counter(s for _, _, s in self.requests())

    def close(self) -> None:
        self.client.close()
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._fh.close()
