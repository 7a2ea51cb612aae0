"""A store you can trust to read (issue 12, item 5): damaged rows name the session and the field;
reading never changes a byte (side files included); read-only files and folders can be read;
a second writer of a session is refused while the first lives and takes over when it is gone
(SIGKILL, or a stopped process whose lease expired), without losing a rollout."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import unprivileged

from knitcap.errors import StoreError
from knitcap.learn.session import LearningSession, SessionConfig
from knitcap.store import SCHEMA_VERSION, Store
from knitcap.worlds.toy import ToyWorld

FIXTURES = Path(__file__).parent / "fixtures"


def _tree(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()
    }


def _make(db: Path, *, running: bool = False) -> None:
    world = ToyWorld()
    with Store(db) as store:
        LearningSession.create(
            world, SessionConfig(seed=3, max_rollouts=16, stop_rule="budget"), store, world_name="toy"
        ).run()
        if running:
            s = LearningSession.create(world, SessionConfig(seed=4, max_rollouts=40), store, world_name="toy")
            c = s.next_candidates()[0]
            s.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))


def _leave_wal(db: Path, statement: str) -> None:
    """One more commit that stays in the -wal, as a killed writer leaves it."""
    code = (
        "import os, sqlite3, sys\n"
        "con = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "con.execute('PRAGMA wal_autocheckpoint=0')\n"
        "con.execute(sys.argv[2])\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code, str(db), statement], check=True, timeout=60)
    assert Path(f"{db}-wal").stat().st_size > 0 and Path(f"{db}-shm").exists()


def _read_all(store: Store) -> None:
    for rec in store.sessions():
        store.generations(rec.id)
        store.rollouts(rec.id)


def _cli(
    *args: str, prefix: list[str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*(prefix or []), sys.executable, "-m", "knitcap", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


DAMAGES = [
    ("UPDATE sessions SET config = '{oops' WHERE id = 2", 2, "sessions.config", "not valid JSON"),
    (
        "UPDATE sessions SET world_details = '[1]' WHERE id = 1",
        1,
        "sessions.world_details",
        "not a JSON object",
    ),
    (
        "UPDATE generations SET mean = 'null' WHERE session_id = 1 AND gen = 2",
        1,
        "generations.mean",
        "generation 2",
    ),
    ("UPDATE generations SET mean = '[0.5, NaN]' WHERE session_id = 2", 2, "generations.mean", "NaN"),
    (
        "UPDATE generations SET sigma = 'big' WHERE session_id = 1 AND gen = 1",
        1,
        "generations.sigma",
        "'big'",
    ),
    (
        "UPDATE rollouts SET controls = '[1, true]' WHERE session_id = 1 AND rollout_index = 5",
        1,
        "rollouts.controls",
        "rollout 5",
    ),
    ("UPDATE rollouts SET f = NULL WHERE session_id = 2 AND status = 'done'", 2, "rollouts.f", "NULL"),
    (
        "UPDATE rollouts SET details = x'ff' WHERE session_id = 1 AND rollout_index = 0",
        1,
        "rollouts.details",
        "",
    ),
]


@pytest.mark.parametrize(("sql", "sid", "field", "detail"), DAMAGES, ids=[d[2] for d in DAMAGES])
def test_a_damaged_row_names_the_session_and_the_field(
    tmp_path: Path, sql: str, sid: int, field: str, detail: str
) -> None:
    db = tmp_path / "s.sqlite"
    _make(db, running=True)
    con = sqlite3.connect(db)
    con.execute(sql)
    con.commit()
    con.close()
    before = _tree(tmp_path)
    for readonly in (True, False):
        with Store(db, readonly=readonly) as store, pytest.raises(StoreError) as err:
            _read_all(store)
        msg = str(err.value)
        assert f"session {sid} in {db} is damaged: {field}" in msg and detail in msg and "\n" not in msg
    # the session a resume reads is refused the same way, and nothing was written
    with Store(db) as store, pytest.raises(StoreError, match=field.replace(".", r"\.")):
        s = LearningSession.resume(store, sid, world=ToyWorld())
        _read_all(store)
        s.next_candidates()
    assert _tree(tmp_path) == before


def test_opening_and_reading_change_nothing_side_files_included(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    _make(db, running=True)
    _leave_wal(db, "UPDATE sessions SET stop_reason = 'in the wal' WHERE id = 1")
    before = _tree(tmp_path)
    assert set(before) == {"s.sqlite", "s.sqlite-wal", "s.sqlite-shm"}
    for readonly in (True, False):
        with Store(db, readonly=readonly) as store:
            _read_all(store)
            assert store.session(1).stop_reason == "in the wal"  # read through the killed writer's -wal
            assert store.resolve("latest") == 2
        assert _tree(tmp_path) == before, f"readonly={readonly}"
    # a refused resume (a session that is finished is not written) leaves it all too
    with Store(db) as store:
        LearningSession.resume(store, 1, world=ToyWorld())
    assert _tree(tmp_path) == before
    # the first write recovers the -wal and carries on
    with Store(db) as store:
        s = LearningSession.resume(store, 2, world=ToyWorld())
        c = s.next_candidates()[0]
        s.report(c.rollout_id, ToyWorld().rollout(c.policy, seed=c.seed))
        assert store.session(1).stop_reason == "in the wal"


def test_a_version_1_store_is_migrated_by_its_first_write_only(tmp_path: Path) -> None:
    db = tmp_path / "old.sqlite"
    shutil.copyfile(FIXTURES / "store-v1.sqlite", db)
    before = _tree(tmp_path)
    with Store(db) as store:
        _read_all(store)
        assert store.lease(1) is None
    assert _tree(tmp_path) == before
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert con.execute("PRAGMA user_version").fetchone()[0] == 1
    con.close()
    with Store(db) as store:
        sid = store.sessions()[-1].id
        store.acquire(sid)
        assert store.lease(sid).holder is not None
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == str(
        SCHEMA_VERSION
    )
    assert con.execute("SELECT holder FROM leases").fetchall() == [(None,)]  # released by close
    con.close()


@pytest.mark.parametrize(
    "place",
    [
        "read-only file",
        "read-only folder",
        "read-only folder, killed writer",
        "read-only folder, -wal without -shm",
    ],
)
def test_read_only_stores_can_be_listed_shown_exported_and_plotted(tmp_path: Path, place: str) -> None:
    prefix = unprivileged.prefix()
    folder = tmp_path / "store"
    folder.mkdir()
    db = folder / "s.sqlite"
    _make(db, running=True)
    expected_reason = "budget"
    if "killed" in place or "without" in place:
        _leave_wal(db, "UPDATE sessions SET stop_reason = 'in the wal' WHERE id = 1")
        expected_reason = "in the wal"
        if "without" in place:
            Path(f"{db}-shm").unlink()
    out = tmp_path / "out"
    out.mkdir()
    before = _tree(folder)
    for f in folder.iterdir():
        os.chmod(f, 0o444)
    if "folder" in place:
        os.chmod(folder, 0o555)
    try:
        listed = _cli("sessions", "list", "--db", str(db), "--json", prefix=prefix)
        shown = _cli("sessions", "show", "1", "--db", str(db), "--json", prefix=prefix)
        exported = _cli(
            "sessions", "export", "2", "--db", str(db), "--out", str(out / "r.json"), prefix=prefix
        )
        plotted = _cli("plot", "session", "1", "--db", str(db), "--out", str(out / "p.png"), prefix=prefix)
        resumed = _cli("learn", "--db", str(db), "--resume", "2", "--json", prefix=prefix)
    finally:
        os.chmod(folder, 0o755)
        for f in folder.iterdir():
            os.chmod(f, 0o644)
    for proc in (listed, shown, exported, plotted):
        assert proc.returncode == 0, proc.stderr
    assert [r["rollouts"] for r in json.loads(listed.stdout)] == [16, 1]
    assert json.loads(shown.stdout)["stop_reason"] == expected_reason
    exported_rows = json.loads((out / "r.json").read_text())
    assert (
        exported_rows["session"] == 2 and [r["status"] for r in exported_rows["rollouts"]].count("done") == 1
    )
    assert (out / "p.png").read_bytes()[:4] == b"\x89PNG"
    # a writer is told, in one line, and nothing changed
    assert resumed.returncode == 2 and resumed.stderr.count("knitcap: error:") == 1, resumed.stderr
    assert "read-only" in resumed.stderr and "Traceback" not in resumed.stderr
    assert _tree(folder) == before


def _trace(store: Store, sid: int) -> list[tuple]:
    return [(r.rollout_index, r.seed, tuple(r.controls), r.outcome, r.f) for r in store.rollouts(sid)]


def _done(db: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return int(con.execute("SELECT count(*) FROM rollouts WHERE status = 'done'").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_a_second_writer_is_refused_then_takes_over_from_a_killed_one(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    args = ["--world", "toy", "--seed", "7", "--max-rollouts", "60", "--surrogate", "preselect"]
    first = subprocess.Popen(
        [sys.executable, "-m", "knitcap", "learn", "--db", str(db), "--pace", "0.25", "--json", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        t_end = time.monotonic() + 90
        while _done(db) < 5 and time.monotonic() < t_end and first.poll() is None:
            time.sleep(0.05)
        assert first.poll() is None and _done(db) >= 5, "the first writer did not get going"
        second = _cli("learn", "--db", str(db), "--resume", "1", "--json")
        assert second.returncode == 2, second.stderr
        lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("knitcap: error:"), second.stderr
        assert f"pid {first.pid}" in lines[0] and "being written by another process" in lines[0]
        assert first.poll() is None  # the first writer carries on, untouched
        os.kill(first.pid, signal.SIGKILL)
    finally:
        if first.poll() is None:
            first.kill()
        first.communicate()
    killed_at = _done(db)
    third = _cli("learn", "--db", str(db), "--resume", "1", "--json")
    assert third.returncode == 0, third.stderr
    assert json.loads(third.stdout.strip().splitlines()[-1])["rollouts"] == 60
    world = ToyWorld()
    with Store(tmp_path / "ref.sqlite") as ref:
        s = LearningSession.create(
            world, SessionConfig(seed=7, max_rollouts=60, surrogate="preselect"), ref, world_name="toy"
        )
        s.run()
        reference = _trace(ref, s.id)
    with Store(db, readonly=True) as store:
        assert _trace(store, 1) == reference  # nothing lost, nothing twice
        assert store.lease(1).holder is None
    assert 5 <= killed_at < 60


HOLDER = """
import sys, time
from pathlib import Path
from knitcap.errors import StoreError
from knitcap.store import Store
store = Store(sys.argv[1], lease_ttl=0.6)
store.acquire(1)
print("held", flush=True)
go = Path(sys.argv[2])
while not go.exists():
    time.sleep(0.02)
try:
    store.end_generation(1, 99, told=True, snapshot=None, mean=[0.5], sigma=0.1, told_f=[], n_real=0,
                         n_model=0, info={})
    print("wrote")
except StoreError as exc:
    print("refused:", exc)
"""


def test_a_stopped_writer_loses_its_lease_and_cannot_write_after_waking(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    _make(db)
    go = tmp_path / "go"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(db), str(go)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with Store(db) as other:
            with pytest.raises(StoreError, match="being written by another process"):
                other.acquire(1)
            os.kill(holder.pid, signal.SIGSTOP)
            time.sleep(1.5)  # > its 0.6 s lease: alive, but silent
            other.acquire(1)  # taken over
            assert other.lease(1).pid == os.getpid()
            os.kill(holder.pid, signal.SIGCONT)
            go.touch()
            out, _ = holder.communicate(timeout=60)
            assert out.startswith("refused:") and "lost its lease" in out, out
            assert [g.gen for g in other.generations(1)][-1] != 99
    finally:
        if holder.poll() is None:
            os.kill(holder.pid, signal.SIGCONT)
            holder.kill()
            holder.communicate()


def test_a_reader_that_resumed_a_moving_session_cannot_write_it(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    _make(db, running=True)
    world = ToyWorld()
    with Store(db) as late, Store(db) as early:
        stale = LearningSession.resume(early, 2, world=world)  # reads the session (no write yet)
        fresh = LearningSession.resume(late, 2, world=world)
        for c in fresh.next_candidates()[:2]:
            fresh.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))
        late.release(2)
        with pytest.raises(StoreError, match="written by another process while this one read it"):
            for c in stale.next_candidates():
                stale.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))


def test_a_store_being_written_can_be_read_meanwhile(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    writer = subprocess.Popen(
        [
            *[sys.executable, "-m", "knitcap"],
            "learn",
            "--db",
            str(db),
            "--world",
            "toy",
            "--seed",
            "5",
            "--max-rollouts",
            "60",
            "--pace",
            "0.1",
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        seen = []
        t_end = time.monotonic() + 120
        while len(seen) < 8 and time.monotonic() < t_end and writer.poll() is None:
            if _done(db) > 0:
                with Store(db, readonly=True) as store:
                    seen.append(len([r for r in store.rollouts(1) if r.status == "done"]))
            time.sleep(0.3)
        assert writer.poll() is None and len(seen) == 8, (seen, writer.poll())
        assert seen == sorted(seen) and seen[-1] > seen[0]
    finally:
        writer.kill()
        writer.communicate()
