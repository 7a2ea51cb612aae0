"""The SQLite session store: sessions, generations, rollouts and optimizer snapshots.

One file holds any number of learning sessions. Every rollout is committed (WAL journal,
``synchronous=FULL``) the moment it is reported, before the next one starts, so a kill at any
instant loses at most the rollout in flight. Tables:

* ``meta``: ``application = knitcap``, ``schema_version`` (also in ``PRAGMA user_version``, and
  ``PRAGMA application_id`` = 0x4B4E4954, "KNIT"); versions and migrations in
  :mod:`knitcap.store.schema`.
* ``sessions``: world, its parameters and details, the configuration (JSON), status
  ("running" or "finished"), stop reason, solved, the result (JSON), time stamps.
* ``generations``: one row per told generation (generation 0 is the initial state): the pickled
  engine snapshot (optimizer + surrogate) after the tell, the mean mapped into the box, sigma,
  the values told, the counts of real and model evaluations.
* ``rollouts``: one row per real rollout, written as "pending" when the rollout is planned and
  completed with its outcome, f, world details and time stamps when it is reported.
* ``leases``: which process writes which session (:mod:`knitcap.store.lease`): a second writer of
  a session is refused while the first is alive, and takes over once it is gone.
* ``console_events`` (only in stores the operator's console used; written by
  :mod:`knitcap.console.journal` on its own connection): every press (run, STOP, label) the
  moment it is made, so a restart of the console resumes where the operator stood.

An existing file is first opened read-only and checked; a file that is not an SQLite database,
is damaged, belongs to another application, or has a newer schema raises
:class:`~knitcap.errors.StoreError` and is never modified. Opening and reading a store never
changes it (side files included): the write connection is opened by the first write, which also
migrates an older schema. ``Store(path, readonly=True)`` reads stores in read-only files and
folders. Every row is checked as it is read (:mod:`knitcap.store.records`): a damaged one raises
one line naming the session and the field. Snapshots are pickles: open only stores you trust, as
with any pickle.
"""

from __future__ import annotations

import operator
import os
import secrets
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from knitcap.errors import StoreError
from knitcap.store.lease import LeaseHolder, default_ttl
from knitcap.store.records import (
    GenerationRecord,
    RolloutRecord,
    SessionRecord,
    generation_from_row,
    rollout_from_row,
    session_from_row,
)
from knitcap.store.schema import (
    ReadConnection,
    check_existing,
    create_schema,
    migrate,
    one_line,
    readonly_shm_in_use,
)

MAX_ID = 2**63 - 1


def now() -> str:
    """A UTC time stamp, ISO 8601 with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _dumps(obj: Any) -> str:
    import json

    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def _sql_error(path: Path, exc: sqlite3.Error, doing: str) -> StoreError:
    text = str(exc)
    if "readonly" in text or "read-only" in text:
        return StoreError(
            f"{path} is read-only: cannot {doing} (copy the store to a writable place or fix its permissions)"
        )
    if "locked" in text or "busy" in text:
        return StoreError(f"{path} is busy: another process held its write lock for over 10 s; try again")
    return StoreError(f"{path}: cannot {doing} ({one_line(text)})")


def _writable(path: Path) -> bool:
    """Whether SQLite can write the store: the file, and its folder (for the -wal and -shm files)
    unless both exist and are writable. Checked first, so that a read-only store gets no side files."""
    if path.exists() and not os.access(path, os.W_OK):
        return False
    sides = [Path(f"{path}{s}") for s in ("-wal", "-shm")]
    if all(p.exists() for p in sides):
        return all(os.access(p, os.W_OK) for p in sides)
    return os.access(path.absolute().parent, os.W_OK)


class Store(LeaseHolder):
    """A session database (module docstring). Thread-safe: connections behind one lock.

    ``create``: make a new store when there is none (else :class:`StoreError`); ``readonly``:
    never write (reading read-only files and folders works); ``lease_ttl``: seconds after which a
    silent writer's lease is free (default 30, or ``KNITCAP_LEASE_TTL``).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        create: bool = True,
        readonly: bool = False,
        lease_ttl: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.readonly = readonly
        self.lease_ttl = float(lease_ttl) if lease_ttl is not None else default_ttl()
        self._lock = threading.RLock()
        self._rw: sqlite3.Connection | None = None
        self._ro: ReadConnection | None = None
        self._token = secrets.token_hex(12)
        self._held: set[int] = set()
        self._lost: dict[int, str] = {}
        self._seen: dict[int, int] = {}
        self._beat: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._ro = check_existing(self.path, strict=readonly)
        if self._ro is None:
            if readonly or not create:
                raise StoreError(f"no knitcap session store at {self.path}")
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"cannot create the store {self.path}: {exc.strerror}") from None
            with self._tx("create the store") as con:
                create_schema(con)

    # -- connections ------------------------------------------------------------------------------
    def _reader(self) -> sqlite3.Connection:
        if self._closed:
            raise StoreError(f"the store {self.path} is closed")
        if self._rw is not None:
            return self._rw
        if self._ro is None or self._ro.stale():
            if self._ro is not None:
                self._ro.close()
            self._ro = None
            try:
                self._ro = ReadConnection(self.path, strict=self.readonly)
            except sqlite3.Error as exc:
                raise _sql_error(self.path, exc, "read it") from None
        return self._ro.con

    def _writer(self) -> sqlite3.Connection:
        if self.readonly:
            raise StoreError(f"{self.path} was opened read-only")
        if self._closed:
            raise StoreError(f"the store {self.path} is closed")
        if self._rw is None:
            # SQLite shares a file's -shm map between the connections of a process: the reading one
            # goes first, so that the writer's is its own
            if self._ro is not None:
                self._ro.close()
                self._ro = None
            if not _writable(self.path):
                raise StoreError(
                    f"{self.path} is read-only: cannot write it (copy the store to a writable place or fix "
                    "its permissions)"
                )
            if readonly_shm_in_use(self.path):
                raise StoreError(
                    f"{self.path} is open read-only elsewhere in this process; "
                    "close that store before writing"
                )
            con = None
            try:
                con = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
                con.execute("PRAGMA busy_timeout=10000")
                con.execute("PRAGMA journal_mode=WAL")
                con.execute("PRAGMA synchronous=FULL")
                con.execute("PRAGMA foreign_keys=ON")
            except sqlite3.Error as exc:
                if con is not None:
                    con.close()
                raise _sql_error(self.path, exc, "open it for writing") from None
            self._rw = con
        return self._rw

    @contextmanager
    def _tx(self, doing: str = "write it") -> Iterator[sqlite3.Connection]:
        with self._lock:
            con = self._writer()
            try:
                con.execute("BEGIN IMMEDIATE")
                migrate(con)
            except sqlite3.Error as exc:
                if con.in_transaction:
                    con.execute("ROLLBACK")
                raise _sql_error(self.path, exc, doing) from None
            try:
                yield con
                con.execute("COMMIT")
            except BaseException as exc:
                if con.in_transaction:
                    con.execute("ROLLBACK")
                if isinstance(exc, sqlite3.Error):
                    raise _sql_error(self.path, exc, doing) from None
                raise

    def _query(self, sql: str, args: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            con = self._reader()
            try:
                return con.execute(sql, args).fetchall()
            except sqlite3.Error as exc:
                raise _sql_error(self.path, exc, "read it") from None

    def _has_table(self, name: str) -> bool:
        rows = self._query("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,))
        return bool(rows)

    def close(self) -> None:
        """Release this store's leases and close it (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._stop.set()
        if self._beat is not None:
            self._beat.join(timeout=5)
        with self._lock:
            try:
                if self._rw is not None and self._held:
                    try:
                        self._rw.execute("BEGIN IMMEDIATE")
                        self._rw.execute("UPDATE leases SET holder = NULL WHERE holder = ?", (self._token,))
                        self._rw.execute("COMMIT")
                    except sqlite3.Error:
                        if self._rw.in_transaction:
                            self._rw.execute("ROLLBACK")
                self._held.clear()
            finally:
                self._closed = True
                if self._rw is not None:
                    self._rw.close()
                if self._ro is not None:
                    self._ro.close()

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
        the generation row: snapshot, mean, sigma); returns the session id, leased to this store."""
        t = now()
        with self._tx("create a session") as con:
            cur = con.execute(
                "INSERT INTO sessions (created_at, updated_at, world, world_params, world_details, config, "
                "status) VALUES (?, ?, ?, ?, ?, ?, 'running')",
                (t, t, world, _dumps(world_params), _dumps(world_details), _dumps(config)),
            )
            sid = int(cur.lastrowid)
            self._hold(con, sid)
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

    def _name(self) -> str:
        return str(self.path)

    def session(self, session_id: int) -> SessionRecord:
        sid = self._check_id(session_id)
        rows = self._query("SELECT * FROM sessions WHERE id = ?", (sid,))
        if not rows:
            raise StoreError(f"no session {session_id} in {self.path}")
        return session_from_row(self._name(), rows[0])

    def sessions(self) -> list[SessionRecord]:
        return [session_from_row(self._name(), r) for r in self._query("SELECT * FROM sessions ORDER BY id")]

    def _check_id(self, ref: Any) -> int:
        try:
            sid = -1 if isinstance(ref, bool) else operator.index(ref)
        except TypeError:
            sid = -1
        if not 1 <= sid <= MAX_ID:
            raise StoreError(f"a session is a positive id (1 to {MAX_ID}) or 'latest', got {ref!r}")
        return sid

    def resolve(self, ref: str | int) -> int:
        """A session id from an id or ``"latest"`` (the most recently created session)."""
        if isinstance(ref, str) and ref.strip().lower() == "latest":
            rows = self._query("SELECT max(id) FROM sessions")
            if rows[0][0] is None:
                raise StoreError(f"{self.path} holds no sessions")
            return int(rows[0][0])
        if isinstance(ref, str):
            text = ref.strip()
            if not (text.isascii() and text.isdigit()):
                raise StoreError(f"a session is a positive id or 'latest', got {ref!r}")
            ref = int(text)
        sid = self._check_id(ref)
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
        self._hold(con, session_id)
        con.execute(
            "UPDATE sessions SET status = 'finished', stop_reason = ?, solved = ?, result = ?, "
            "updated_at = ? "
            "WHERE id = ?",
            (stop_reason, int(solved), _dumps(result), now(), session_id),
        )
        # a finished session is written no more: its lease is free at once
        con.execute(
            "UPDATE leases SET holder = NULL WHERE session_id = ? AND holder = ?", (session_id, self._token)
        )
        self._held.discard(session_id)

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
        with self._tx(f"store generation {gen} of session {session_id}") as con:
            self._hold(con, session_id)
            self._insert_generation(con, session_id, gen, **row)
            if finish is not None:
                self.finish_session(con, session_id, **finish)
            else:
                con.execute("UPDATE sessions SET updated_at = ? WHERE id = ?", (now(), session_id))

    def latest_snapshot(self, session_id: int) -> tuple[int, bytes]:
        """(generation, snapshot) of the last told generation: where a resume starts. A writable
        store remembers the session's write count here, so that its first write can tell whether
        another process wrote the session since (then the resumed state is stale and refused).
        To refuse a session another live process holds before any work, call
        :meth:`check_not_busy` first."""
        sid = self._check_id(session_id)
        with self._lock:
            if not self.readonly:
                lease = self.lease(sid)
                self._seen[sid] = lease.writes if lease is not None else 0
            rows = self._query(
                "SELECT gen, snapshot FROM generations "
                "WHERE session_id = ? AND told = 1 AND snapshot IS NOT NULL "
                "ORDER BY gen DESC LIMIT 1",
                (sid,),
            )
        if not rows:
            raise StoreError(f"session {sid} has no optimizer snapshot")
        gen, snap = rows[0]
        if isinstance(gen, bool) or not isinstance(gen, int) or not isinstance(snap, bytes):
            raise StoreError(
                f"session {sid} in {self.path} is damaged: generations.snapshot of generation {gen!r} "
                "is not a snapshot; nothing was changed (restore the store from a backup)"
            )
        return gen, snap

    def generations(self, session_id: int) -> list[GenerationRecord]:
        rows = self._query(
            "SELECT session_id, gen, finished_at, told, mean, sigma, told_f, n_real, n_model, info "
            "FROM generations WHERE session_id = ? ORDER BY gen",
            (self._check_id(session_id),),
        )
        return [generation_from_row(self._name(), r) for r in rows]

    # -- rollouts ---------------------------------------------------------------------------------
    def add_rollouts(self, session_id: int, rows: list[dict[str, Any]]) -> list[int]:
        """Insert planned rollouts (keys gen, batch, pos, rollout_index, seed, controls); returns ids."""
        t = now()
        ids = []
        with self._tx(f"plan rollouts of session {session_id}") as con:
            self._hold(con, session_id)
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
        with self._tx(f"record rollout {rollout_id}") as con:
            owner = con.execute("SELECT session_id FROM rollouts WHERE id = ?", (int(rollout_id),)).fetchone()
            if owner is None:
                raise StoreError(f"rollout {rollout_id} is not a pending rollout")
            self._hold(con, int(owner[0]))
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

    def rollouts(
        self, session_id: int, *, gen: int | None = None, min_gen: int | None = None
    ) -> list[RolloutRecord]:
        """The session's rollouts in order (optionally of one generation, or from ``min_gen`` on)."""
        sql = "SELECT * FROM rollouts WHERE session_id = ?"
        args: list[Any] = [self._check_id(session_id)]
        if gen is not None:
            sql += " AND gen = ?"
            args.append(int(gen))
        if min_gen is not None:
            sql += " AND gen >= ?"
            args.append(int(min_gen))
        return [rollout_from_row(self._name(), r) for r in self._query(sql + " ORDER BY rollout_index", args)]

    def count_rollouts(self, session_id: int, *, max_gen: int | None = None) -> int:
        sql = "SELECT count(*) FROM rollouts WHERE session_id = ?"
        args: list[Any] = [self._check_id(session_id)]
        if max_gen is not None:
            sql += " AND gen <= ?"
            args.append(int(max_gen))
        return int(self._query(sql, args)[0][0])

    def rollout(self, rollout_id: int) -> RolloutRecord:
        try:
            rid = -1 if isinstance(rollout_id, bool) else operator.index(rollout_id)
        except TypeError:
            rid = -1
        if not 0 <= rid <= MAX_ID:
            raise StoreError(f"no rollout {rollout_id!r} in {self.path}")
        rows = self._query("SELECT * FROM rollouts WHERE id = ?", (rid,))
        if not rows:
            raise StoreError(f"no rollout {rollout_id} in {self.path}")
        return rollout_from_row(self._name(), rows[0])
