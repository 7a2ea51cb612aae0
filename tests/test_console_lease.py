"""One console per robot session: the store's writer lease (issue 12, item 5; paper §VII-C)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

from console_live import LiveConsole


def test_a_second_console_cannot_drive_the_same_session_until_the_first_is_gone(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    first = LiveConsole(db, speed=50.0, duration=1.0)
    second = None
    try:
        st = first.client.post("/api/sessions", json={"seed": 4, "popsize": 4}).json()
        sid = st["session"]["id"]
        path = st["next"]["path"]
        assert first.client.post(path + "/run").status_code == 200
        first.wait_phase("label")
        second = LiveConsole(db, speed=50.0, duration=1.0)  # the same store, the same session
        st2 = second.state()
        assert st2["session"] is None and "not resumed" in st2["message"]
        r = second.client.post(f"/api/sessions/{sid}/open")
        assert r.status_code == 409 and "another process" in r.json()["detail"]
        # the first console is killed: the second takes the session over, nothing lost
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(10)
        r = second.client.post(f"/api/sessions/{sid}/open")
        assert r.status_code == 200, r.text
        st2 = r.json()
        assert st2["phase"] == "label" and st2["job"]["path"] == path  # the executed rollout waits
        assert second.client.post(path + "/label", json={"label": "failed"}).status_code == 200
        assert second.state()["session"]["rollouts"] == 1
    finally:
        first.close()
        if second is not None:
            second.close()
        time.sleep(0)
