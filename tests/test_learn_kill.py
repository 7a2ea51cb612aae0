"""A learning session killed with SIGKILL at random moments, many times, and resumed each time,
ends with the same rollouts and final state as an uninterrupted run."""

from __future__ import annotations

import json
import os
import pickle
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from knitcap.learn.session import LearningSession, SessionConfig
from knitcap.store import Store
from knitcap.worlds.toy import ToyWorld

SEED, BUDGET = 7, 90
ARGS = ["--world", "toy", "--seed", str(SEED), "--max-rollouts", str(BUDGET), "--surrogate", "preselect"]
PACE = "0.02"
KILLS = 8


def _trace(store: Store, sid: int) -> list[tuple]:
    return [
        (
            r.rollout_index,
            r.gen,
            r.batch,
            r.pos,
            r.seed,
            tuple(r.controls),
            r.outcome,
            r.theta_fail,
            r.phi_mean,
            r.f,
        )
        for r in store.rollouts(sid)
    ]


def _done(db: Path) -> int | None:
    """Finished rollouts in the store (None while it has no session), read without a Store."""
    if not db.exists():
        return None
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            if not con.execute("SELECT count(*) FROM sessions").fetchone()[0]:
                return None
            return int(con.execute("SELECT count(*) FROM rollouts WHERE status = 'done'").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return None


def _launch(db: Path, resume: bool) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "knitcap", "learn", "--db", str(db), "--pace", PACE, "--json"]
    cmd += ["--resume", "latest"] if resume else ARGS
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_and_resume(tmp_path: Path) -> None:
    db = tmp_path / "killed.sqlite"
    rng = np.random.default_rng(2026)
    kills_at: list[int | None] = []
    last = None
    for attempt in range(KILLS + 3):
        before = _done(db)
        proc = _launch(db, resume=before is not None)
        if len(kills_at) < KILLS:
            if attempt == 0:  # once during start-up / session creation
                time.sleep(float(rng.uniform(0.2, 1.5)))
            else:  # otherwise once the run is rolling out again, a random moment later
                t_end = time.monotonic() + 60
                while proc.poll() is None and time.monotonic() < t_end and (_done(db) or 0) <= (before or 0):
                    time.sleep(0.005)
                time.sleep(float(rng.uniform(0.0, 0.15)))
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                proc.communicate()
                kills_at.append(_done(db))
                continue
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        last = json.loads(out.strip().splitlines()[-1])
        break
    assert last is not None, "the session never finished"
    assert len(kills_at) == KILLS
    assert len({k for k in kills_at if k is not None and 0 < k < BUDGET}) >= 3, kills_at
    assert set(last) == {"session", "solved", "rollouts", "mean", "best_f"}

    world = ToyWorld()
    cfg = SessionConfig(seed=SEED, max_rollouts=BUDGET, surrogate="preselect")
    with Store(tmp_path / "ref.sqlite") as ref_store:
        ref = LearningSession.create(world, cfg, ref_store, world_name="toy")
        result = ref.run()
        reference = _trace(ref_store, ref.id)
        ref_gens = [(g.gen, g.mean, g.sigma, g.told_f) for g in ref_store.generations(ref.id)]
        ref_next = pickle.loads(ref_store.latest_snapshot(ref.id)[1])["optimizer"].ask()
    with Store(db, create=False) as store:
        (rec,) = store.sessions()
        assert rec.finished
        assert _trace(store, rec.id) == reference
        assert [(g.gen, g.mean, g.sigma, g.told_f) for g in store.generations(rec.id)] == ref_gens
        nxt = pickle.loads(store.latest_snapshot(rec.id)[1])["optimizer"].ask()
        assert all(np.array_equal(a, b) for a, b in zip(nxt, ref_next, strict=True))
    assert (
        last["rollouts"] == result.rollouts
        and last["mean"] == result.mean
        and last["best_f"] == result.best_f
    )
