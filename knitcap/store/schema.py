"""The store's schema, its migrations, and opening a file without changing it.

Schema versions (``PRAGMA user_version``, also ``meta.schema_version``):

* 1: meta, sessions, generations, rollouts (the stores written up to the lease's introduction).
* 2: + ``leases`` (:mod:`knitcap.store.lease`). A version-1 store is migrated in the transaction of
  its first write, never by reading it.

Reading never changes a store, side files included: a store without a ``-wal`` file is the whole
database and is opened ``immutable``; one whose -wal another process has open (a running writer)
is read as SQLite shares a database; a killed writer's -wal is read through a read-only ``-shm``
(``readonly_shm``) or from a private copy in a temporary folder (:class:`ReadConnection`).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import stat
import struct
import sys
import tempfile
import urllib.parse
from pathlib import Path

from knitcap.errors import StoreError
from knitcap.store.lease import LEASE_TABLE

SCHEMA_VERSION = 2
APPLICATION_ID = 0x4B4E4954  # "KNIT"
SQLITE_MAGIC = b"SQLite format 3\x00"

SCHEMA_V1 = """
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

REQUIRED_TABLES = {"meta", "sessions", "generations", "rollouts"}


def _statements(script: str) -> list[str]:
    return [s for s in script.strip().split(";") if s.strip()]


def _v1_to_v2(con: sqlite3.Connection) -> None:
    con.execute(LEASE_TABLE)


MIGRATIONS = {1: _v1_to_v2}
"""``MIGRATIONS[v](con)`` takes a store from version v to v + 1 inside the caller's transaction."""


def create_schema(con: sqlite3.Connection) -> None:
    """Create the current schema in an empty database (inside the caller's transaction)."""
    for stmt in _statements(SCHEMA_V1):
        con.execute(stmt)
    for v in range(1, SCHEMA_VERSION):
        MIGRATIONS[v](con)
    con.execute("INSERT INTO meta VALUES ('application', 'knitcap')")
    con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
    con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def migrate(con: sqlite3.Connection) -> int:
    """Bring the store to :data:`SCHEMA_VERSION` (inside the caller's write transaction); returns
    the version it had."""
    version = int(con.execute("PRAGMA user_version").fetchone()[0])
    if version == 0:  # a new, empty database: create_schema follows
        return 0
    for v in range(version, SCHEMA_VERSION):
        MIGRATIONS[v](con)
    if version < SCHEMA_VERSION:
        con.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
        con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    return version


def one_line(text: str, limit: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def side_file(path: Path, suffix: str) -> Path:
    return Path(str(path) + suffix)


def _uri(path: Path, query: str) -> str:
    return f"file:{urllib.parse.quote(str(path.resolve()))}?{query}"


_RO_SHM: dict[tuple[int, int], int] = {}
"""Files this process reads with a read-only -shm: SQLite shares one -shm map per file and process,
so no writable connection may open one of them meanwhile (:func:`readonly_shm_in_use`)."""


def _file_key(path: Path) -> tuple[int, int]:
    st = path.stat()
    return (st.st_dev, st.st_ino)


def readonly_shm_in_use(path: Path) -> bool:
    """Whether this process reads ``path`` with a read-only -shm (then a writer here would fail)."""
    try:
        return _RO_SHM.get(_file_key(path), 0) > 0
    except OSError:
        return False


def wal_in_use(path: Path) -> bool | None:
    """Whether another process has the store open: every SQLite connection to a WAL database holds
    a lock on the lock bytes of its -shm (offset 120, 9 bytes) for as long as it is open; asked with
    ``F_GETLK``, which takes no lock. None where that cannot be asked (not Linux)."""
    if sys.platform != "linux":
        return None
    import fcntl

    try:
        fd = os.open(side_file(path, "-shm"), os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return None
    try:
        query = struct.pack("=hh4xqqi4x", fcntl.F_WRLCK, os.SEEK_SET, 120, 9, 0)
        answer = fcntl.fcntl(fd, fcntl.F_GETLK, query)
        return struct.unpack("=hh4xqqi4x", answer)[0] != fcntl.F_UNLCK
    except OSError:
        return None
    finally:
        os.close(fd)


class ReadConnection:
    """A read-only connection (module docstring); :meth:`stale` tells when the files changed so
    that another ``kind`` is due:

    * "immutable": no -wal, the main file is the whole database;
    * "shared": another process has the store open (a writer is running): read as SQLite shares
      a database between processes (the files change anyway);
    * "wal" (``strict``, read-only stores): a killed writer's -wal and -shm, read with the -shm
      opened read-only, so that no byte changes (a writable store in this process must then wait
      for this connection to close: SQLite shares one -shm map per file and process);
    * "copy": a killed writer's -wal without its -shm, or (not ``strict``: a writable store before
      its first write) with it: a private copy is read, so that refusing the store changes nothing.
    """

    def __init__(self, path: Path, *, strict: bool = True) -> None:
        self.path = path
        self.strict = strict
        self.kind = self.wanted(path, strict)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._key: tuple[int, int] | None = None
        self.con = self._open()

    @staticmethod
    def wanted(path: Path, strict: bool) -> str:
        if not side_file(path, "-wal").exists():
            return "immutable"
        if not side_file(path, "-shm").exists():
            return "copy"
        live = wal_in_use(path)
        if live is not False:  # a writer is running (or it cannot be told): SQLite's own sharing
            return "shared"
        return "wal" if strict else "copy"  # a killed writer's files: never touched

    def stale(self) -> bool:
        return self.wanted(self.path, self.strict) != self.kind

    def _connect(self, uri: str) -> sqlite3.Connection:
        con = sqlite3.connect(uri, uri=True, check_same_thread=False, timeout=10)
        try:
            con.execute("PRAGMA query_only = 1")
            con.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except BaseException:
            con.close()
            raise
        return con

    def _open(self) -> sqlite3.Connection:
        if self.kind == "immutable":
            return self._connect(_uri(self.path, "mode=ro&immutable=1"))
        if self.kind == "shared":
            return self._connect(_uri(self.path, "mode=ro"))
        if self.kind == "wal":
            try:
                key = _file_key(self.path)
                con = self._connect(_uri(self.path, "mode=ro&readonly_shm=1"))
                _RO_SHM[key] = _RO_SHM.get(key, 0) + 1
                self._key = key
                return con
            except (sqlite3.OperationalError, OSError):
                self.kind = "copy"  # e.g. a -shm this process may not read: read a private copy
        self._tmp = tempfile.TemporaryDirectory(prefix="knitcap-store-")
        copy = Path(self._tmp.name) / "store.sqlite"
        try:
            shutil.copyfile(self.path, copy)
            wal = side_file(self.path, "-wal")
            if wal.exists():
                shutil.copyfile(wal, side_file(copy, "-wal"))
        except OSError as exc:
            raise StoreError(f"cannot read {self.path}: {exc.strerror or exc}") from None
        return self._connect(_uri(copy, "mode=rw"))

    def close(self) -> None:
        try:
            self.con.close()
        finally:
            if self._key is not None:
                left = _RO_SHM.get(self._key, 1) - 1
                if left > 0:
                    _RO_SHM[self._key] = left
                else:
                    _RO_SHM.pop(self._key, None)
                self._key = None
            if self._tmp is not None:
                self._tmp.cleanup()
                self._tmp = None


def check_existing(path: Path, *, strict: bool = True) -> ReadConnection | None:
    """Open an existing file read-only and check it is a knitcap store. Returns the open read
    connection, or None if there is no file or it is empty (a new store may be created there);
    raises :class:`StoreError` otherwise, having changed nothing."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StoreError(f"cannot read {path}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise StoreError(f"{path} is a directory, not a knitcap session store; give the store's file")
    if not stat.S_ISREG(st.st_mode):
        raise StoreError(
            f"{path} is not a regular file (a FIFO, socket or device), not a knitcap session store"
        )
    try:
        with path.open("rb") as fh:
            head = fh.read(100)
    except OSError as exc:
        raise StoreError(f"cannot read {path}: {exc.strerror}") from None
    if not head:
        return None
    if not head.startswith(SQLITE_MAGIC):
        raise StoreError(f"{path} is not a knitcap session store (not an SQLite database); left untouched")
    try:
        reader = ReadConnection(path, strict=strict)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot open {path} read-only ({one_line(str(exc))}); left untouched") from None
    try:
        con = reader.con
        app_id = con.execute("PRAGMA application_id").fetchone()[0]
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if app_id != APPLICATION_ID:
            if not tables and version == 0:
                reader.close()
                return None
            raise StoreError(
                f"{path} is an SQLite database of another application, not a knitcap store; left untouched"
            )
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"{path} has store schema version {version}, newer than this knitcap "
                f"({SCHEMA_VERSION}); upgrade knitcap. Left untouched"
            )
        if version < 1 or not REQUIRED_TABLES <= tables or (version >= 2 and "leases" not in tables):
            raise StoreError(
                f"{path} is an incomplete knitcap store (schema version {version}); left untouched"
            )
        check = [r[0] for r in con.execute("PRAGMA quick_check(1)")]
        if check != ["ok"]:
            raise StoreError(f"{path} is damaged ({one_line(check[0])}); left untouched")
    except sqlite3.DatabaseError as exc:
        reader.close()
        raise StoreError(
            f"{path} is damaged or not a knitcap store ({one_line(str(exc))}); left untouched"
        ) from None
    except BaseException:
        reader.close()
        raise
    return reader
