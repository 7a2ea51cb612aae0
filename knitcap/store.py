"""The SQLite session store: sessions, generations, rollouts and optimizer snapshots.

One file holds any number of learning sessions. Every rollout is committed (WAL journal,
``synchronous=FULL``) the moment it is reported, before the next one starts, so a kill at any
instant loses at most the rollout in flight. Tables:

* ``meta``: ``application = knitcap``, ``schema_version`` (also in ``PRAGMA user_version``, and
  ``PRAGMA application_id`` = 0x4B4E4954, "KNIT").
* ``sessions``: world, its parameters and details, the configuration (JSON), status
  ("running" or "finished"), stop reason, solved, the result (JSON), time stamps.
* ``generations``: one row per told generation (generation 0 is the initial state): the pickled
  engine snapshot (optimizer + surrogate) after the tell, the mean mapped into the box, sigma,
  the values told, the counts of real and model evaluations.
* ``rollouts``: one row per real rollout, written as "pending" when the rollout is planned and
  completed with its outcome, f, world details and time stamps when it is reported.
* ``console_events`` (only in stores the operator's console used; written by
  :mod:`knitcap.console.journal` on its own connection): every press (run, STOP, label) the
  moment it is made, so a restart of the console resumes where the operator stood.

An existing file is first opened read-only and checked; a file that is not an SQLite database,
is damaged, belongs to another application, or has a newer schema raises
:class:`~knitcap.errors.StoreError` and is never modified. Snapshots are pickles: open only
stores you trust, as with any pickle.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import urllib.parse
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from knitcap.errors import StoreError

SCHEMA_VERSION = 1
APPLICATION_ID = 0x4B4E4954  # "KNIT"
SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    world TEXT NOT NULL,
    world_params TEXT NOT NULL,
    world_details TEXT NOT NULL,
    config TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('running', 'finished')),
    stop_reason TEXT,
    solved INTEGER NOT NULL DEFAULT 0,
    result TEXT
);
CREATE TABLE generations (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    gen INTEGER NOT NULL,
    finished_at TEXT NOT NULL,
    told INTEGER NOT NULL,
    snapshot BLOB,
    mean TEXT NOT NULL,
    sigma REAL NOT NULL,
    told_f TEXT NOT NULL,
    n_real INTEGER NOT NULL,
    n_model INTEGER NOT NULL,
    info TEXT NOT NULL,
    PRIMARY KEY (session_id, gen)
);
CREATE TABLE rollouts (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    gen INTEGER NOT NULL,
    batch INTEGER NOT NULL,
    pos INTEGER NOT NULL,
    rollout_index INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    controls TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('pending', 'done')),
    outcome TEXT,
    theta_fail REAL,
    phi_mean REAL,
    f REAL,
    details TEXT,
    planned_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    UNIQUE (session_id, gen, batch, pos),
    UNIQUE (session_id, rollout_index)
);
CREATE INDEX rollouts_by_session ON rollouts (session_id, rollout_index);
"""


def now() -> str:
    """A UTC time stamp, ISO 8601 with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


@dataclass(frozen=True)
class SessionRecord:
    """A stored session."""

    id: int
    created_at: str
    updated_at: str
    world: str
    world_params: dict[str, Any]
    world_details: dict[str, Any]
    config: dict[str, Any]
    status: str
    stop_reason: str | None
    solved: bool
    result: dict[str, Any] | None

    @property
    def finished(self) -> bool:
        return self.status == "finished"


@dataclass(frozen=True)
class RolloutRecord:
    """A stored rollout (``status`` "pending" until its outcome is reported)."""

    id: int
    session_id: int
    gen: int
    batch: int
    pos: int
    rollout_index: int
    seed: int
    controls: list[float]
    status: str
    outcome: str | None
    theta_fail: float | None
    phi_mean: float | None
    f: float | None
    details: dict[str, Any] | None
    planned_at: str
    started_at: str | None
    finished_at: str | None

    def to_row(self) -> dict[str, Any]:
        """A flat row for exports (one column per control point)."""
        row: dict[str, Any] = {
            "session": self.session_id,
            "rollout": self.rollout_index,
            "id": self.id,
            "generation": self.gen,
            "batch": self.batch,
            "position": self.pos,
            "seed": self.seed,
        }
        for i, c in enumerate(self.controls):
            row[f"p{i + 1}"] = c
        row.update(
            {
                "status": self.status,
                "outcome": self.outcome,
                "theta_fail": self.theta_fail,
                "phi_mean": self.phi_mean,
                "f": self.f,
                "details": json.dumps(self.details) if self.details is not None else None,
                "planned_at": self.planned_at,
                "started_at": self.started_at,
                "finished_at": self.finished_at,
            }
        )
        return row


@dataclass(frozen=True)
class GenerationRecord:
    """A stored generation (without its snapshot)."""

    session_id: int
    gen: int
    finished_at: str
    told: bool
    mean: list[float]
    sigma: float
    told_f: list[float]
    n_real: int
    n_model: int
    info: dict[str, Any]


def _check_existing(path: Path) -> bool:
    """Check an existing file read-only. Returns True if it is an initialised knitcap store,
    False if it is empty (a new store may be created in it); raises StoreError otherwise."""
    try:
        with path.open("rb") as fh:
            head = fh.read(100)
    except OSError as exc:
        raise StoreError(f"cannot read {path}: {exc.strerror}") from None
    if not head:
        return False
    if not head.startswith(SQLITE_MAGIC):
        raise StoreError(f"{path} is not a knitcap session store (not an SQLite database); left untouched")
    # Without a -wal file the main file is the whole database: open it immutable, so that not even
    # the -wal/-shm side files are created. With one (after a crash) read it through the WAL.
    wal = Path(str(path) + "-wal")
    mode = "mode=ro" if wal.exists() else "mode=ro&immutable=1"
    uri = f"file:{urllib.parse.quote(str(path.resolve()))}?{mode}"
    try:
        con = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot open {path} read-only: {exc}") from None
    try:
        app_id = con.execute("PRAGMA application_id").fetchone()[0]
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if app_id != APPLICATION_ID:
            if not tables and version == 0:
                return False
            raise StoreError(
                f"{path} is an SQLite database of another application, not a knitcap store; left untouched"
            )
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"{path} has store schema version {version}, newer than this knitcap "
                f"({SCHEMA_VERSION}); upgrade knitcap. Left untouched"
            )
        if version < 1 or not {"meta", "sessions", "generations", "rollouts"} <= tables:
            raise StoreError(
                f"{path} is an incomplete knitcap store (schema version {version}); left untouched"
            )
        check = [r[0] for r in con.execute("PRAGMA quick_check(1)")]
        if check != ["ok"]:
            raise StoreError(f"{path} is damaged ({_one_line(check[0])}); left untouched")
    except sqlite3.DatabaseError as exc:
        raise StoreError(
            f"{path} is damaged or not a knitcap store ({_one_line(str(exc))}); left untouched"
        ) from None
    finally:
        con.close()
    return True


def _one_line(text: str, limit: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _dumps(obj: Any) -> str:
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


class Store:
    """A session database (module docstring). Thread-safe: one connection behind a lock."""

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        self.path = Path(path)
        exists = self.path.exists() and _check_existing(self.path)
        if not exists and not create:
            raise StoreError(f"no knitcap session store at {self.path}")
        if not exists:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._con = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
            self._con.execute("PRAGMA journal_mode=WAL")
            self._con.execute("PRAGMA synchronous=FULL")
            self._con.execute("PRAGMA foreign_keys=ON")
            self._con.execute("PRAGMA busy_timeout=10000")
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open {self.path}: {exc}") from None
        self._lock = threading.RLock()
        if not exists:
            with self._tx() as con:
                for stmt in _SCHEMA.strip().split(";"):
                    if stmt.strip():
                        con.execute(stmt)
                con.execute("INSERT INTO meta VALUES ('application', 'knitcap')")
                con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    # -- plumbing ---------------------------------------------------------------------------------
    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._con.execute("BEGIN IMMEDIATE")
            try:
                yield self._con
            except BaseException:
                self._con.execute("ROLLBACK")
                raise
            self._con.execute("COMMIT")

    def _query(self, sql: str, args: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            return self._con.execute(sql, args).fetchall()

    def close(self) -> None:
        with self._lock:
            self._con.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sessions ---------------------------------------------------------------------------------
    def create_session(
        self,
        *,
        world: str,
        world_params: dict[str, Any],
        world_details: dict[str, Any],
        config: dict[str, Any],
        initial: dict[str, Any],
    ) -> int:
        """Insert a running session and its generation 0 (``initial``: the keyword arguments of
        the generation row: snapshot, mean, sigma); returns the session id."""
        t = now()
        with self._tx() as con:
            cur = con.execute(
                "INSERT INTO sessions (created_at, updated_at, world, world_params, world_details, config, "
                "status) VALUES (?, ?, ?, ?, ?, ?, 'running')",
                (t, t, world, _dumps(world_params), _dumps(world_details), _dumps(config)),
            )
            sid = int(cur.lastrowid)
            self._insert_generation(
                con, sid, 0, told=True, told_f=[], n_real=0, n_model=0, info={}, **initial
            )
        return sid

    def _insert_generation(
        self,
        con: sqlite3.Connection,
        session_id: int,
        gen: int,
        *,
        told: bool,
        snapshot: bytes | None,
        mean: list[float],
        sigma: float,
        told_f: list[float],
        n_real: int,
        n_model: int,
        info: dict[str, Any],
    ) -> None:
        con.execute(
            "INSERT INTO generations VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                session_id,
                gen,
                now(),
                int(told),
                snapshot,
                _dumps(mean),
                float(sigma),
                _dumps(told_f),
                n_real,
                n_model,
                _dumps(info),
            ),
        )

    def _session_from_row(self, r: tuple[Any, ...]) -> SessionRecord:
        return SessionRecord(
            id=r[0],
            created_at=r[1],
            updated_at=r[2],
            world=r[3],
            world_params=json.loads(r[4]),
            world_details=json.loads(r[5]),
            config=json.loads(r[6]),
            status=r[7],
            stop_reason=r[8],
            solved=bool(r[9]),
            result=_loads(r[10]),
        )

    def session(self, session_id: int) -> SessionRecord:
        rows = self._query("SELECT * FROM sessions WHERE id = ?", (int(session_id),))
        if not rows:
            raise StoreError(f"no session {session_id} in {self.path}")
        return self._session_from_row(rows[0])

    def sessions(self) -> list[SessionRecord]:
        return [self._session_from_row(r) for r in self._query("SELECT * FROM sessions ORDER BY id")]

    def resolve(self, ref: str | int) -> int:
        """A session id from an id or ``"latest"`` (the most recently created session)."""
        if isinstance(ref, str) and ref.strip().lower() == "latest":
            rows = self._query("SELECT max(id) FROM sessions")
            if rows[0][0] is None:
                raise StoreError(f"{self.path} holds no sessions")
            return int(rows[0][0])
        try:
            sid = int(ref)
        except (TypeError, ValueError):
            raise StoreError(f"a session is an id or 'latest', got {ref!r}") from None
        self.session(sid)
        return sid

    def finish_session(
        self,
        con: sqlite3.Connection,
        session_id: int,
        *,
        stop_reason: str,
        solved: bool,
        result: dict[str, Any],
    ) -> None:
        con.execute(
            "UPDATE sessions SET status = 'finished', stop_reason = ?, solved = ?, result = ?, "
            "updated_at = ? "
            "WHERE id = ?",
            (stop_reason, int(solved), _dumps(result), now(), session_id),
        )

    # -- generations ------------------------------------------------------------------------------
    def end_generation(
        self,
        session_id: int,
        gen: int,
        *,
        finish: dict[str, Any] | None = None,
        **row: Any,
    ) -> None:
        """Store generation ``gen`` (snapshot and statistics) and, in the same transaction, finish
        the session if ``finish`` (stop_reason, solved, result) is given."""
        with self._tx() as con:
            self._insert_generation(con, session_id, gen, **row)
            if finish is not None:
                self.finish_session(con, session_id, **finish)
            else:
                con.execute("UPDATE sessions SET updated_at = ? WHERE id = ?", (now(), session_id))

    def latest_snapshot(self, session_id: int) -> tuple[int, bytes]:
        """(generation, snapshot) of the last told generation."""
        rows = self._query(
            "SELECT gen, snapshot FROM generations "
            "WHERE session_id = ? AND told = 1 AND snapshot IS NOT NULL "
            "ORDER BY gen DESC LIMIT 1",
            (session_id,),
        )
        if not rows:
            raise StoreError(f"session {session_id} has no optimizer snapshot")
        return int(rows[0][0]), bytes(rows[0][1])

    def generations(self, session_id: int) -> list[GenerationRecord]:
        rows = self._query(
            "SELECT session_id, gen, finished_at, told, mean, sigma, told_f, n_real, n_model, info "
            "FROM generations WHERE session_id = ? ORDER BY gen",
            (session_id,),
        )
        return [
            GenerationRecord(
                r[0],
                r[1],
                r[2],
                bool(r[3]),
                json.loads(r[4]),
                r[5],
                json.loads(r[6]),
                r[7],
                r[8],
                json.loads(r[9]),
            )
            for r in rows
        ]

    # -- rollouts ---------------------------------------------------------------------------------
    def add_rollouts(self, session_id: int, rows: list[dict[str, Any]]) -> list[int]:
        """Insert planned rollouts (keys gen, batch, pos, rollout_index, seed, controls); returns ids."""
        t = now()
        ids = []
        with self._tx() as con:
            for r in rows:
                cur = con.execute(
                    "INSERT INTO rollouts (session_id, gen, batch, pos, rollout_index, seed, controls, "
                    "status, "
                    "planned_at) VALUES (?, ?, ?, ?, ?, ?, ?, 'pending', ?)",
                    (
                        session_id,
                        r["gen"],
                        r["batch"],
                        r["pos"],
                        r["rollout_index"],
                        int(r["seed"]),
                        _dumps([float(c) for c in r["controls"]]),
                        t,
                    ),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def record_outcome(
        self,
        rollout_id: int,
        *,
        outcome: dict[str, Any],
        f: float,
        started_at: str | None = None,
        finished_at: str | None = None,
    ) -> None:
        """Complete a pending rollout with its outcome (``Outcome.to_dict()``) and f; committed
        durably before this returns."""
        with self._tx() as con:
            cur = con.execute(
                "UPDATE rollouts SET status = 'done', outcome = ?, theta_fail = ?, phi_mean = ?, f = ?, "
                "details = ?, "
                "started_at = ?, finished_at = ? WHERE id = ? AND status = 'pending'",
                (
                    outcome["outcome"],
                    outcome["theta_fail"],
                    outcome["phi_mean"],
                    float(f),
                    _dumps(outcome.get("details") or {}),
                    started_at,
                    finished_at or now(),
                    int(rollout_id),
                ),
            )
            if cur.rowcount != 1:
                raise StoreError(f"rollout {rollout_id} is not a pending rollout")

    def _rollout_from_row(self, r: tuple[Any, ...]) -> RolloutRecord:
        return RolloutRecord(
            id=r[0],
            session_id=r[1],
            gen=r[2],
            batch=r[3],
            pos=r[4],
            rollout_index=r[5],
            seed=r[6],
            controls=json.loads(r[7]),
            status=r[8],
            outcome=r[9],
            theta_fail=r[10],
            phi_mean=r[11],
            f=r[12],
            details=_loads(r[13]),
            planned_at=r[14],
            started_at=r[15],
            finished_at=r[16],
        )

    def rollouts(
        self, session_id: int, *, gen: int | None = None, min_gen: int | None = None
    ) -> list[RolloutRecord]:
        """The session's rollouts in order (optionally of one generation, or from ``min_gen`` on)."""
        sql = "SELECT * FROM rollouts WHERE session_id = ?"
        args: list[Any] = [session_id]
        if gen is not None:
            sql += " AND gen = ?"
            args.append(gen)
        if min_gen is not None:
            sql += " AND gen >= ?"
            args.append(min_gen)
        return [self._rollout_from_row(r) for r in self._query(sql + " ORDER BY rollout_index", args)]

    def count_rollouts(self, session_id: int, *, max_gen: int | None = None) -> int:
        sql = "SELECT count(*) FROM rollouts WHERE session_id = ?"
        args: list[Any] = [session_id]
        if max_gen is not None:
            sql += " AND gen <= ?"
            args.append(max_gen)
        return int(self._query(sql, args)[0][0])

    def rollout(self, rollout_id: int) -> RolloutRecord:
        rows = self._query("SELECT * FROM rollouts WHERE id = ?", (int(rollout_id),))
        if not rows:
            raise StoreError(f"no rollout {rollout_id} in {self.path}")
        return self._rollout_from_row(rows[0])
