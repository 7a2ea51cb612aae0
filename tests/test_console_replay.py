"""The console says when a resumed session's open generation did not replay bit for bit (a store
moved from another machine: knitcap.learn.loop.REPLAY_RTOL), and drives it on."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from console_live import LiveConsole

from knitcap.store import Store


def test_a_session_from_another_machine_resumes_with_a_note(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    first = LiveConsole(db, speed=50.0, duration=1.0)
    try:
        st = first.client.post("/api/sessions", json={"seed": 4, "popsize": 4}).json()
        sid = st["session"]["id"]
        path = st["next"]["path"]
        assert first.client.post(path + "/run").status_code == 200
        first.wait_phase("label")
        assert first.client.post(path + "/label", json={"label": "failed"}).status_code == 200
    finally:
        first.close()
    with Store(db) as store:
        row = next(r for r in store.rollouts(sid) if r.status == "done")
        assert row.gen == store.latest_snapshot(sid)[0] + 1  # in the open generation
    moved = [c * (1.0 + 1e-12) for c in row.controls]  # another CPU's rounding
    con = sqlite3.connect(db)
    with con:
        con.execute("UPDATE rollouts SET controls = ? WHERE id = ?", (json.dumps(moved), row.id))
    con.close()
    second = LiveConsole(db, speed=50.0, duration=1.0)
    try:
        r = second.client.post(f"/api/sessions/{sid}/open")
        assert r.status_code == 200, r.text
        st = r.json()
        assert "not bit for bit" in st["message"] and st["session"]["rollouts"] == 1
        nxt = st["next"]["path"]
        assert nxt != path  # the reported rollout is not handed out again
        assert second.client.post(nxt + "/run").status_code == 200
        second.wait_phase("label")
        assert second.client.post(nxt + "/label", json={"label": "failed"}).status_code == 200
        assert second.state()["session"]["rollouts"] == 2
    finally:
        second.close()
    with Store(db) as store:
        assert next(r for r in store.rollouts(sid) if r.id == row.id).controls == moved
