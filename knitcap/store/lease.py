"""Who may write a session: a lease in the store (table ``leases``, one row a session).

A writer holds a session's lease while it writes it: its holder token (one per open
:class:`~knitcap.store.Store`), the host, the process id and that process's start time, and a
heartbeat its store refreshes every ``ttl / 3`` seconds from a background thread. Another writer of
the same session is refused while the holder is alive. The lease is taken over

* at once when the holder ran on this host (same host name and PID namespace) and its process is
  gone (killed, crashed: no such PID, a zombie, or a PID reused by a younger process), or
* when its heartbeat is older than its ``ttl`` (a holder on another host, or a stopped process).

Every write checks, in its own transaction, that the lease is still its own (a stopped writer
that wakes up after a take-over is refused: fencing), and counts itself in ``writes``: a writer
that read a session and finds, when it first writes, that the count moved since its read, built
on a stale state and is refused too.
"""

from __future__ import annotations

import os
import socket
import sqlite3
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any

from knitcap.errors import StoreError

LEASE_TABLE = """
CREATE TABLE leases (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id),
    holder TEXT,
    host TEXT,
    pid INTEGER,
    pid_start TEXT,
    acquired_at TEXT,
    heartbeat_at REAL,
    ttl REAL,
    writes INTEGER NOT NULL DEFAULT 0
)
"""

DEFAULT_TTL = 30.0
"""Seconds without a heartbeat after which a lease is free (override: ``KNITCAP_LEASE_TTL``)."""


def default_ttl() -> float:
    """The lease time-to-live: ``KNITCAP_LEASE_TTL`` seconds if set (> 0), else 30 s."""
    try:
        v = float(os.environ.get("KNITCAP_LEASE_TTL", DEFAULT_TTL))
    except ValueError:
        return DEFAULT_TTL
    return v if 0 < v < 1e6 else DEFAULT_TTL


@cache
def this_host() -> str:
    """This machine as a lease sees it: the host name and the PID namespace (two containers of one
    name do not share PIDs, so neither may judge the other's processes)."""
    try:
        ns = os.readlink("/proc/self/ns/pid")
    except OSError:
        ns = ""
    return f"{socket.gethostname()}/{ns}" if ns else socket.gethostname()


def process_start(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot, from /proc) or None if there is
    no such process or it is a zombie; on systems without /proc, "?" for a live PID."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read().decode("ascii", "replace")
    except FileNotFoundError:
        return None
    except OSError:
        return _kill0(pid)
    fields = stat[stat.rfind(")") + 2 :].split()
    if not fields or fields[0] in ("Z", "X"):
        return None
    return fields[19] if len(fields) > 19 else "?"


def _kill0(pid: int) -> str | None:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return "?"
    return "?"


@dataclass(frozen=True)
class Lease:
    """A lease row."""

    session_id: int
    holder: str | None
    host: str | None
    pid: int | None
    pid_start: str | None
    heartbeat_at: float | None
    ttl: float | None
    writes: int

    @classmethod
    def from_row(cls, r: tuple[Any, ...]) -> Lease:
        return cls(r[0], r[1], r[2], r[3], r[4], r[5], r[6], int(r[7] or 0))

    def alive(self, now: float | None = None) -> bool:
        """Whether the holder may still be writing (module docstring)."""
        if self.holder is None:
            return False
        now = time.time() if now is None else now
        ttl = self.ttl if isinstance(self.ttl, (int, float)) and self.ttl > 0 else DEFAULT_TTL
        if not isinstance(self.heartbeat_at, (int, float)) or now - self.heartbeat_at > ttl:
            return False
        if self.host == this_host() and isinstance(self.pid, int):
            start = process_start(self.pid)
            if start is None or (self.pid_start not in (None, "?") and start not in ("?", self.pid_start)):
                return False
        return True

    def describe(self, now: float | None = None) -> str:
        now = time.time() if now is None else now
        age = (
            ""
            if self.heartbeat_at is None
            else f", last heartbeat {max(0.0, now - self.heartbeat_at):.0f} s ago"
        )
        host = (self.host or "?").split("/")[0]
        return f"pid {self.pid} on {host}{age}"


LEASE_COLUMNS = "session_id, holder, host, pid, pid_start, heartbeat_at, ttl, writes"


class LeaseHolder:
    """The lease half of :class:`knitcap.store.Store` (module docstring): the store's write
    methods call :meth:`_hold` inside their transaction. It uses the store's ``_tx``, ``_query``
    and ``_has_table`` and the attributes below."""

    path: Path
    readonly: bool
    lease_ttl: float
    _lock: threading.RLock
    _rw: sqlite3.Connection | None
    _token: str
    _held: set[int]
    _lost: dict[int, str]
    _seen: dict[int, int]
    _beat: threading.Thread | None
    _stop: threading.Event
    _closed: bool

    def lease(self, session_id: int) -> Lease | None:
        """The lease row of a session (None if it was never written by a leasing knitcap)."""
        if not self._has_table("leases"):
            return None
        rows = self._query(f"SELECT {LEASE_COLUMNS} FROM leases WHERE session_id = ?", (int(session_id),))
        return Lease.from_row(rows[0]) if rows else None

    def _busy(self, sid: int, lease: Lease) -> StoreError:
        return StoreError(
            f"session {sid} in {self.path} is being written by another process ({lease.describe()}); "
            "wait for it to finish or stop it, then resume (a killed writer on this host is taken over "
            f"at once, one elsewhere after {lease.ttl or self.lease_ttl:.0f} s without a heartbeat)"
        )

    def check_not_busy(self, session_id: int) -> None:
        """Refuse (read-only check) when another live process holds the session's lease."""
        lease = self.lease(session_id)
        if lease is not None and lease.holder != self._token and lease.alive():
            raise self._busy(session_id, lease)

    def _hold(self, con: sqlite3.Connection, sid: int) -> None:
        """Inside a write transaction: make sure this store holds ``sid``'s lease and count the write."""
        if sid in self._lost:
            raise StoreError(self._lost[sid])
        row = con.execute(f"SELECT {LEASE_COLUMNS} FROM leases WHERE session_id = ?", (sid,)).fetchone()
        t = time.time()
        if row is not None and row[1] == self._token:
            con.execute(
                "UPDATE leases SET heartbeat_at = ?, writes = writes + 1 WHERE session_id = ?", (t, sid)
            )
            self._seen.pop(sid, None)
            return
        lease = Lease.from_row(row) if row is not None else None
        if sid in self._held:
            who = "another process" if lease is None or lease.holder is None else lease.describe(t)
            self._lost[sid] = (
                f"session {sid} in {self.path}: this process lost its lease (no heartbeat for over "
                f"{self.lease_ttl:.0f} s) and {who} took the session over; nothing more was written"
            )
            self._held.discard(sid)
            raise StoreError(self._lost[sid])
        if lease is not None and lease.alive(t):
            raise self._busy(sid, lease)
        writes = lease.writes if lease is not None else 0
        if sid in self._seen and self._seen[sid] != writes:
            raise StoreError(
                f"session {sid} in {self.path} was written by another process while this one read it; "
                "nothing was written: run the command again"
            )
        stamp = datetime.now(UTC).isoformat(timespec="microseconds")
        values = (self._token, this_host(), os.getpid(), process_start(os.getpid()), stamp, t, self.lease_ttl)
        if lease is None:
            con.execute(
                "INSERT INTO leases (session_id, holder, host, pid, pid_start, acquired_at, heartbeat_at, "
                "ttl, writes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 1)",
                (sid, *values),
            )
        else:
            con.execute(
                "UPDATE leases SET holder = ?, host = ?, pid = ?, pid_start = ?, acquired_at = ?, "
                "heartbeat_at = ?, ttl = ?, writes = writes + 1 WHERE session_id = ?",
                (*values, sid),
            )
        self._held.add(sid)
        self._seen.pop(sid, None)
        self._start_heartbeat()

    def acquire(self, session_id: int) -> None:
        """Take the session's lease now (refused while another live process holds it)."""
        with self._tx(f"take session {session_id}") as con:
            self._hold(con, int(session_id))

    def release(self, session_id: int) -> None:
        """Give the session's lease back (another process may then write it)."""
        with self._lock:
            if int(session_id) not in self._held:
                return
            with self._tx("release a session") as con:
                con.execute(
                    "UPDATE leases SET holder = NULL WHERE session_id = ? AND holder = ?",
                    (int(session_id), self._token),
                )
            self._held.discard(int(session_id))

    def _start_heartbeat(self) -> None:
        if self._beat is None:
            self._beat = threading.Thread(target=self._heartbeat, name="knitcap-store-lease", daemon=True)
            self._beat.start()

    def _heartbeat(self) -> None:
        interval = max(0.05, self.lease_ttl / 3)
        while not self._stop.wait(interval):
            with self._lock:
                if self._closed or self._rw is None or not self._held:
                    continue
                try:
                    self._rw.execute("BEGIN IMMEDIATE")
                    self._rw.execute(
                        "UPDATE leases SET heartbeat_at = ? WHERE holder = ?", (time.time(), self._token)
                    )
                    self._rw.execute("COMMIT")
                except sqlite3.Error:
                    if self._rw.in_transaction:
                        self._rw.execute("ROLLBACK")
