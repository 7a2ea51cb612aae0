"""A resume's replay of the open generation: bit-exact on the writing machine, within
``REPLAY_RTOL`` elsewhere (the stored controls kept), refused beyond it (the store untouched).

The cross-machine case is made here by moving a stored open-generation rollout's controls by a
relative rounding-sized amount in the SQLite file, as another CPU's rounding would have."""

from __future__ import annotations

import json
import math
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from knitcap.errors import StoreError
from knitcap.learn.loop import REPLAY_RTOL, replay_deviation
from knitcap.learn.session import LearningSession, SessionConfig
from knitcap.store import Store
from knitcap.worlds.toy import ToyWorld

WORLD = ToyWorld()
finite = st.floats(-10.0, 10.0, allow_nan=False)


@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=8))
def test_deviation_is_the_largest_relative_difference(pairs: list[tuple[float, float]]) -> None:
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    brute = max(abs(x - y) / (1.0 + abs(x)) for x, y in pairs)
    assert replay_deviation(a, b) == pytest.approx(brute, rel=1e-12, abs=0.0)
    assert replay_deviation(a, a.copy()) == 0.0


def test_deviation_of_unlike_candidates_is_infinite() -> None:
    assert replay_deviation(np.zeros(6), np.zeros(5)) == math.inf
    assert replay_deviation(np.array([0.0, math.nan]), np.zeros(2)) == math.inf
    assert replay_deviation(np.zeros(2), np.array([math.inf, 0.0])) == math.inf


def _interrupted(db: Path, *, surrogate: str = "preselect", at_least: int = 12) -> int:
    """A stored session stopped after ``at_least`` or more reports, inside a generation whose
    first rollouts are reported and whose others are pending."""
    cfg = SessionConfig(seed=5, surrogate=surrogate, max_rollouts=40, stop_rule="budget")
    with Store(db) as store:
        s = LearningSession.create(WORLD, cfg, store, world_name="toy")
        done = 0
        while True:
            cands = s.next_candidates()
            assert cands, "the session finished before a generation was left half done"
            gen = store.latest_snapshot(s.id)[0]
            open_rows = [r for r in store.rollouts(s.id) if r.gen == gen + 1]
            if done >= at_least and any(r.status == "done" for r in open_rows):
                return s.id
            s.report(cands[0].rollout_id, WORLD.rollout(cands[0].policy, seed=cands[0].seed))
            done += 1


def _nudge(db: Path, sid: int, rel: float) -> tuple[int, list[float]]:
    """Move the first done rollout of the open generation by ``rel`` x (1 + |c|) in each control."""
    with Store(db) as store:
        gen = store.latest_snapshot(sid)[0]
        row = next(r for r in store.rollouts(sid) if r.gen == gen + 1 and r.status == "done")
    moved = [c + rel * (1.0 + abs(c)) * (1 if i % 2 else -1) for i, c in enumerate(row.controls)]
    con = sqlite3.connect(db)
    with con:
        con.execute("UPDATE rollouts SET controls = ? WHERE id = ?", (json.dumps(moved), row.id))
    con.close()
    return row.id, moved


def test_same_machine_replay_is_bit_exact(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    sid = _interrupted(db)
    with Store(db) as store:
        s = LearningSession.resume(store, sid, world=WORLD)
        assert s.loop.replayed >= 1
        assert s.replay_deviation == 0.0


@pytest.mark.parametrize("surrogate", ["none", "lq", "failure-structure"])
def test_rounding_sized_drift_resumes_and_keeps_the_stored_controls(tmp_path: Path, surrogate: str) -> None:
    db = tmp_path / "s.sqlite"
    sid = _interrupted(db, surrogate=surrogate)
    rid, moved = _nudge(db, sid, 1e-12)
    with Store(db) as store:
        before = [(r.id, r.controls, r.f, r.status) for r in store.rollouts(sid)]
        s = LearningSession.resume(store, sid, world=WORLD)
        assert 0.5e-12 < s.replay_deviation < 2e-12
        while not s.finished:
            for c in s.next_candidates():
                assert c.rollout_id != rid  # it was done: replayed, not handed out again
                s.report(c.rollout_id, WORLD.rollout(c.policy, seed=c.seed))
        after = {r.id: (r.id, r.controls, r.f, r.status) for r in store.rollouts(sid)}
        assert [after[b[0]] for b in before if b[3] == "done"] == [b for b in before if b[3] == "done"]
        assert after[rid][1] == moved
        assert sum(r.status == "done" for r in store.rollouts(sid)) == 40


def test_a_different_candidate_is_refused_and_the_store_left_as_it_was(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    sid = _interrupted(db)
    rid, _ = _nudge(db, sid, 1e-4)
    before = db.read_bytes()
    with Store(db) as store, pytest.raises(StoreError, match=f"rollout {rid} differs from the replayed"):
        LearningSession.resume(store, sid, world=WORLD)
    assert db.read_bytes() == before


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=300
    )


def test_cli_resume_says_when_the_replay_was_not_bit_exact(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    sid = _interrupted(db)
    _nudge(db, sid, 1e-12)
    r = _cli("learn", "--db", str(db), "--resume", str(sid), "--json")
    assert r.returncode == 0, r.stderr
    assert "not bit for bit" in r.stderr and "stored controls are kept" in r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["rollouts"] == 40


def test_cli_resume_of_a_different_generation_is_one_line_and_exit_2(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    sid = _interrupted(db)
    rid, _ = _nudge(db, sid, 1e-3)
    before = db.read_bytes()
    r = _cli("learn", "--db", str(db), "--resume", str(sid))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"rollout {rid} differs" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert db.read_bytes() == before
    assert REPLAY_RTOL < 1e-3
