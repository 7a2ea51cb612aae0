"""The console's journal: every press of the operator, committed to the session store at once.

The learning session itself lives in the store's own tables (:mod:`knitcap.store`: a label is a
reported rollout). What the store does not hold, the console keeps in one more table of the same
SQLite file, ``console_events`` (created with the first event, so that opening a store, reading it
and refusing it leaves the file as it was; the store's tables are never touched):

    id, session_id, job ("rollout:<id>" or "trial:<evaluation>:<n>" or "evaluation:<id>"),
    kind ("run", "stop", "executed", "aborted", "retry", "label", "evaluation", "error"),
    key (unique when given: the idempotency key of a request), at (UTC ISO time), data (JSON)

Each :meth:`Journal.add` is its own transaction with ``synchronous=FULL`` in WAL mode, so it is on
disk before the request that caused it returns; a restarted console replays the journal to find
where every rollout stood (run but not finished: interrupted; finished but not labelled: waiting
for its label; a STOP: its theta).
"""

from __future__ import annotations

import json
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from knitcap.errors import StoreError
from knitcap.store import now as utc_now

_SCHEMA = """
CREATE TABLE IF NOT EXISTS console_events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL,
    job TEXT NOT NULL,
    kind TEXT NOT NULL,
    key TEXT UNIQUE,
    at TEXT NOT NULL,
    data TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS console_events_job ON console_events (session_id, job);
"""


@dataclass(frozen=True)
class JournalEvent:
    """One row of the journal."""

    id: int
    session_id: int
    job: str
    kind: str
    key: str | None
    at: str
    data: dict[str, Any]


class Journal:
    """The ``console_events`` table of the store at ``path`` (module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._con = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
            self._con.execute("PRAGMA busy_timeout=10000")
            self._con.execute("PRAGMA synchronous=FULL")  # this connection's setting; the file is unchanged
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open the console journal in {self.path}: {exc}") from None
        self._lock = threading.Lock()
        self._ready = False

    def _has_table(self) -> bool:
        if not self._ready:
            row = self._con.execute(
                "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'console_events'"
            ).fetchone()
            self._ready = row is not None
        return self._ready

    def _create(self) -> None:
        """The table and its index, in the first event's transaction (the store is in WAL mode)."""
        for stmt in _SCHEMA.strip().split(";"):
            if stmt.strip():
                self._con.execute(stmt)

    def add(
        self, session_id: int, job: str, kind: str, data: dict[str, Any] | None = None, key: str | None = None
    ) -> tuple[JournalEvent, bool]:
        """Append an event (committed before this returns). With ``key``, an event of the same key
        is returned instead if there is one; the flag tells whether the event is new."""
        with self._lock:
            if key is not None and self._has_table():
                old = self._con.execute("SELECT * FROM console_events WHERE key = ?", (key,)).fetchone()
                if old is not None:
                    return self._event(old), False
            at = utc_now()
            text = json.dumps(data or {}, allow_nan=False, separators=(",", ":"))
            self._con.execute("BEGIN IMMEDIATE")
            try:
                if not self._has_table():
                    self._create()
                cur = self._con.execute(
                    "INSERT INTO console_events (session_id, job, kind, key, at, data) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (int(session_id), job, kind, key, at, text),
                )
                self._con.execute("COMMIT")
            except BaseException:
                self._con.execute("ROLLBACK")
                self._ready = False
                raise
            self._ready = True
            return JournalEvent(int(cur.lastrowid), int(session_id), job, kind, key, at, data or {}), True

    def _event(self, r: tuple[Any, ...]) -> JournalEvent:
        try:
            data = json.loads(r[6])
        except (TypeError, ValueError):
            data = None
        if not isinstance(data, dict):
            raise StoreError(
                f"{self.path}: console event {r[0]} (session {r[1]}, {r[2]}) has damaged data; "
                "the console cannot replay this session"
            )
        return JournalEvent(r[0], r[1], r[2], r[3], r[4], r[5], data)

    def events(
        self, session_id: int, job: str | None = None, kind: str | None = None, job_prefix: str | None = None
    ) -> list[JournalEvent]:
        """Events of a session in order, optionally of one job, one kind, or jobs starting with a prefix."""
        sql = "SELECT * FROM console_events WHERE session_id = ?"
        args: list[Any] = [int(session_id)]
        if job is not None:
            sql += " AND job = ?"
            args.append(job)
        if job_prefix is not None:
            sql += " AND job LIKE ?"
            args.append(job_prefix.replace("%", "") + "%")
        if kind is not None:
            sql += " AND kind = ?"
            args.append(kind)
        with self._lock:
            if not self._has_table():
                return []
            rows = self._con.execute(sql + " ORDER BY id", args).fetchall()
        return [self._event(r) for r in rows]

    def close(self) -> None:
        with self._lock:
            self._con.close()
