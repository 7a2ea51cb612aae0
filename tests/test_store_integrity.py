"""The session store refuses corrupt, foreign and newer databases and never modifies them."""

from __future__ import annotations

import hashlib
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from knitcap.errors import StoreError
from knitcap.learn.session import LearningSession, SessionConfig
from knitcap.store import SCHEMA_VERSION, Store
from knitcap.worlds.toy import ToyWorld


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _make_store(path: Path) -> None:
    with Store(path) as store:
        LearningSession.create(
            ToyWorld(), SessionConfig(seed=2, max_rollouts=40, stop_rule="budget"), store, world_name="toy"
        ).run()
    # a cleanly closed WAL database is checkpointed into the main file
    assert not Path(str(path) + "-wal").exists() or Path(str(path) + "-wal").stat().st_size == 0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=120
    )


def test_store_round_trip(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    _make_store(db)
    with Store(db, create=False) as store:
        (rec,) = store.sessions()
        assert rec.finished and rec.stop_reason == "budget"
        rows = store.rollouts(rec.id)
        assert len(rows) == 40 and all(r.status == "done" for r in rows)
        assert [r.rollout_index for r in rows] == list(range(40))
        assert all(r.planned_at <= r.finished_at for r in rows)
        assert store.generations(rec.id)[0].gen == 0
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()


def test_each_report_is_visible_to_another_connection_at_once(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    store = Store(db)
    world = ToyWorld()
    s = LearningSession.create(world, SessionConfig(seed=4), store, world_name="toy")
    cands = s.next_candidates()
    other = sqlite3.connect(db)
    for i, c in enumerate(cands[:3]):
        s.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))
        done = other.execute("SELECT count(*) FROM rollouts WHERE status = 'done'").fetchone()[0]
        assert done == i + 1
    other.close()
    store.close()


@pytest.mark.parametrize("damage", ["page", "header", "truncate"])
def test_corrupt_database_left_byte_for_byte_unchanged(tmp_path: Path, damage: str) -> None:
    db = tmp_path / "s.sqlite"
    _make_store(db)
    data = bytearray(db.read_bytes())
    if damage == "page":  # scribble over the second page (a table's b-tree)
        data[4096 + 8 : 4096 + 400] = np.random.default_rng(0).integers(0, 256, 392, dtype=np.uint8).tobytes()
    elif damage == "header":
        data[0:16] = b"Not a database!!"
    else:
        data = data[: len(data) // 2 + 100]
    db.write_bytes(bytes(data))
    before = _digest(db)
    with pytest.raises(StoreError):
        with Store(db) as store:  # pragma: no cover - should not open
            store.sessions()
    assert _digest(db) == before
    proc = _cli("learn", "--world", "toy", "--seed", "1", "--db", str(db), "--json")
    assert proc.returncode == 2
    assert proc.stderr.startswith("knitcap: error:") and len(proc.stderr.strip().splitlines()) == 1
    proc = _cli("sessions", "list", "--db", str(db))
    assert proc.returncode == 2
    assert _digest(db) == before
    assert not Path(str(db) + "-wal").exists()


def test_foreign_and_newer_databases(tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE people (name TEXT)")
    con.commit()
    con.close()
    before = _digest(foreign)
    with pytest.raises(StoreError, match="another application"):
        Store(foreign)
    assert _digest(foreign) == before

    newer = tmp_path / "newer.sqlite"
    _make_store(newer)
    con = sqlite3.connect(newer)
    con.execute("PRAGMA user_version = 99")
    con.commit()
    con.close()
    before = _digest(newer)
    with pytest.raises(StoreError, match="newer"):
        Store(newer)
    assert _digest(newer) == before

    text = tmp_path / "notes.sqlite"
    text.write_text("just some text\n")
    with pytest.raises(StoreError):
        Store(text)
    assert text.read_text() == "just some text\n"


def test_empty_file_becomes_a_store(tmp_path: Path) -> None:
    db = tmp_path / "empty.sqlite"
    db.touch()
    with Store(db) as store:
        assert store.sessions() == []
    with pytest.raises(StoreError):
        Store(tmp_path / "missing.sqlite", create=False)
