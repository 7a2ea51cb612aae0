"""A store written before the redesign (commit acac750, ``tests/fixtures/make_store_v1.py``, on the
machine of 14 Dec 2026) still loads, keeps every stored rollout, and each of its interrupted
sessions resumes to the rollouts an uninterrupted session of that code made.

Bit for bit where this machine rounds as the writer's did (the replay of the open generation is then
exact: ``replay_deviation == 0``). Elsewhere the replay lies within ``REPLAY_RTOL`` of the stored
rollouts (measured: within 3e-15 on an AMD EPYC), and the continuation within 1e-9 of the reference
(measured: 7e-14), with the same number of rollouts and the same stop."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from knitcap.learn.loop import REPLAY_RTOL
from knitcap.learn.session import LearningSession
from knitcap.store import Store
from knitcap.worlds.toy import ToyWorld

FIXTURES = Path(__file__).parent / "fixtures"
EXPECTED = json.loads((FIXTURES / "store-v1-expected.json").read_text())
CONTINUATION_TOL = 1e-9


def _hex(values: list[float]) -> list[str]:
    return [float(x).hex() for x in values]


@pytest.mark.parametrize("sid", sorted(EXPECTED, key=int))
def test_old_store_resumes_to_the_uninterrupted_session(tmp_path: Path, sid: str) -> None:
    db = tmp_path / "old.sqlite"
    shutil.copyfile(FIXTURES / "store-v1.sqlite", db)
    exp = EXPECTED[sid]
    world = ToyWorld()
    with Store(db) as store:
        stored = [(r.id, _hex(r.controls), r.status, r.f) for r in store.rollouts(int(sid))]
        s = LearningSession.resume(store, int(sid), world=world)
        assert 0.0 <= s.replay_deviation <= REPLAY_RTOL
        while not s.finished:
            for c in s.next_candidates():
                s.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))
        after = {r.id: r for r in store.rollouts(int(sid))}
        for rid, controls, status, f in stored:  # nothing stored is lost or rewritten
            assert _hex(after[rid].controls) == controls
            if status == "done":
                assert (after[rid].status, after[rid].f) == ("done", f)
        rows = [r for r in after.values() if r.status == "done"]
        res = s.result()
        assert len(rows) == len(exp["rollouts"])
        assert (res.solved, res.stop_reason) == (exp["solved"], exp["stop_reason"])
        got = [[x.hex() for x in r.controls] for r in rows]
        want = [r["controls"] for r in exp["rollouts"]]
        assert got[: len(stored)] == want[: len(stored)]  # the stored rows are the reference's
        if s.replay_deviation == 0.0:
            assert got == want
            assert [float(r.f).hex() for r in rows] == [r["f"] for r in exp["rollouts"]]
            assert _hex(res.mean) == exp["mean"]
        else:
            fx = np.array([[float.fromhex(h) for h in row] for row in want])
            np.testing.assert_allclose(
                np.array([r.controls for r in rows]), fx, rtol=0, atol=CONTINUATION_TOL
            )
            ff = np.array([float.fromhex(r["f"]) for r in exp["rollouts"]])
            np.testing.assert_allclose([r.f for r in rows], ff, rtol=CONTINUATION_TOL, atol=CONTINUATION_TOL)
            fm = np.array([float.fromhex(h) for h in exp["mean"]])
            np.testing.assert_allclose(res.mean, fm, rtol=0, atol=CONTINUATION_TOL)


def test_fixture_is_untouched_by_reading() -> None:
    before = (FIXTURES / "store-v1.sqlite").read_bytes()
    with Store(FIXTURES / "store-v1.sqlite", create=False) as store:
        assert len(store.sessions()) == len(EXPECTED)
    assert (FIXTURES / "store-v1.sqlite").read_bytes() == before
