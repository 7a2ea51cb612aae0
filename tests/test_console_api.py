"""The console's JSON API over the learning session and the store (paper §VII-C).

The sim driver runs the toy world of §VI here (for speed, behind the same driver interface), with
a wide tube so that the paper's majority stop rule fires within a few dozen rollouts.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from knitcap.console.core import Console
from knitcap.console.server import create_app
from knitcap.errors import KnitcapError
from knitcap.worlds.robot.sim import SimDriver
from knitcap.worlds.toy import ToyWorld

LOCAL = "http://127.0.0.1"
WRITE = {"X-Knitcap-Request": "1"}  # what the page sends with every write but STOP


def make_console(tmp_path: Path, **driver: float) -> Console:
    opts = {"speed": 50.0, "prepare_time": 0.0, "tick": 0.002, "stop_on_slip": True, **driver}
    drv = SimDriver(ToyWorld.from_params(half_width=0.2), **opts)  # type: ignore[arg-type]
    return Console(tmp_path / "s.sqlite", drv, out=tmp_path / "out", duration=1.0, samples=40)


def wait_phase(client: TestClient, *phases: str, timeout: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = client.get("/api/state").json()
        if st["phase"] in phases:
            return st
        time.sleep(0.005)
    raise AssertionError(f"phase {st['phase']} is not one of {phases}")


def run_and_label(client: TestClient, st: dict, label: str | None = None) -> dict:
    path = st["next"]["path"]
    assert client.post(path + "/run").status_code == 200
    st = wait_phase(client, "label")
    label = label or st["job"]["simulated"]["outcome"]
    r = client.post(path + "/label", json={"label": label})
    assert r.status_code == 200, r.text
    return r.json()


def test_a_whole_session_through_the_api_until_the_stop_rule(tmp_path: Path) -> None:
    con = make_console(tmp_path)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    st = client.get("/api/state").json()
    assert st["phase"] == "setup" and st["session"] is None
    st = client.post("/api/sessions", json={"n_controls": 6, "popsize": 6, "seed": 1}).json()
    assert st["phase"] == "ready" and st["session"]["lambda"] == 6 and len(st["queue"]) == 6
    t0 = time.monotonic()
    n = 0
    while st["phase"] != "finished" and n < 300:
        st = run_and_label(client, st)
        n += 1
    wall = time.monotonic() - t0
    s = st["session"]
    assert s["finished"] and s["stop_reason"] == "majority" and s["solved"]
    assert s["rollouts"] == n < 300 and n % 6 == 0
    rows = client.get(f"/api/sessions/{s['id']}").json()["rollout_rows"]
    assert len(rows) == n and all(r["status"] == "done" for r in rows)
    last = [r for r in rows if r["generation"] == s["generation"]]
    assert sum(r["outcome"] != "failed" for r in last) * 2 > len(last)  # the paper's rule, from the store
    failed_early = [r for r in rows if r["outcome"] == "failed" and r["theta_fail"] < math.pi]
    assert failed_early  # STOP thetas reached the store
    print(f"\nsession: {n} rollouts, {s['generation']} generations, {wall:.2f} s through the API")
    # the figures
    for name in ("reward", "paths", "head"):
        r = client.get(f"/api/figures/{name}.svg")
        assert r.status_code == 200 and r.headers["content-type"] == "image/svg+xml" and b"<svg" in r.content
    # evaluation: the optimized policy 10 times
    st = client.post("/api/evaluations", json={"trials": 10}).json()
    assert st["phase"] == "evaluating" and st["evaluation"]["trials"] == 10
    eid = st["evaluation"]["id"]
    for _ in range(10):
        st = run_and_label(client, st)
    ev = client.get(f"/api/evaluations/{eid}").json()
    assert ev["labelled"] == 10 and sum(ev["tally"].values()) == 10
    st = client.post(f"/api/evaluations/{eid}/close").json()
    assert st["phase"] == "finished"
    # export: files only in the output folder
    before = {p for p in tmp_path.rglob("*") if p.is_file()}
    r = client.post(f"/api/sessions/{s['id']}/export").json()
    written = {p for p in tmp_path.rglob("*") if p.is_file()} - before
    assert written and all(p.is_relative_to(tmp_path / "out") for p in written)
    assert {"rollouts.csv", "session.json", "optimized-trajectory.json", "reward.svg"} <= {
        p.name for p in written
    }
    csv = client.get(f"/api/sessions/{s['id']}/rollouts.csv")
    assert csv.status_code == 200 and csv.text.count("\n") == n + 1
    con.close()


def test_presses_are_idempotent_and_conflicts_refused(tmp_path: Path) -> None:
    con = make_console(tmp_path, speed=2.0, stop_on_slip=False)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    st = client.post("/api/sessions", json={"seed": 4}).json()
    first, second = st["queue"][0]["path"], st["queue"][1]["path"]
    assert client.post(first + "/label", json={"label": "failed"}).status_code == 409  # not run yet
    client.post(first + "/run")
    client.post(first + "/run")  # a double click
    wait_phase(client, "running")
    assert client.post(second + "/run").status_code == 409  # one robot, one rollout at a time
    time.sleep(0.1)
    a = client.post(first + "/stop").json()
    b = client.post("/api/stop").json()  # the foot pedal, a moment later
    st = wait_phase(client, "label")
    theta = st["job"]["execution"]["theta_stop"]
    assert 0 < theta < math.pi and a["version"] <= b["version"]
    assert client.post(first + "/label", json={"label": "perfect"}).status_code == 400  # it slipped
    r1 = client.post(first + "/label", json={"label": "failed"})
    r2 = client.post(first + "/label", json={"label": "failed"})  # a second tab, the same press
    assert r1.status_code == r2.status_code == 200
    assert client.post(first + "/label", json={"label": "successful"}).status_code == 409
    assert client.post(first + "/label", json={"label": "meh"}).status_code == 422
    rows = client.get(f"/api/sessions/{st['session']['id']}").json()["rollout_rows"]
    done = [r for r in rows if r["status"] == "done"]
    assert len(done) == 1 and done[0]["theta_fail"] == pytest.approx(theta)
    assert client.post("/api/rollouts/99999/run").status_code == 404
    con.close()


class SlowToReturnStop(SimDriver):
    """A driver whose ``stop()`` returns only once the console has journalled the job executed:
    the order in which a stopped robot and a busy web server may meet (a CI run did)."""

    finished: Callable[[], bool] = staticmethod(lambda: True)

    def stop(self) -> float | None:
        theta = super().stop()
        deadline = time.monotonic() + 10.0
        while not self.finished() and time.monotonic() < deadline:
            time.sleep(0.002)
        return theta


@pytest.mark.parametrize("keyed", [False, True])
def test_a_stop_is_journalled_when_the_job_finishes_before_the_press_is(tmp_path: Path, keyed: bool) -> None:
    drv = SlowToReturnStop(
        ToyWorld.from_params(half_width=0.2), speed=2.0, prepare_time=0.0, tick=0.002, stop_on_slip=False
    )
    con = Console(tmp_path / "s.sqlite", drv, out=tmp_path / "out", duration=1.0, samples=40)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    st = client.post("/api/sessions", json={"seed": 4}).json()
    sid, path, key = st["session"]["id"], st["queue"][0]["path"], st["queue"][0]["key"]
    if not keyed:  # the console's lock is not held while the robot stops: the thread finishes first
        drv.finished = lambda: con.board.jobs[key].phase == "executed"  # type: ignore[method-assign]
    client.post(path + "/run")
    wait_phase(client, "running")
    time.sleep(0.1)
    st = client.post(path + "/stop" if keyed else "/api/stop").json()
    st = wait_phase(client, "label")
    assert st["job"]["execution"]["stopped"]
    stops = con.journal.events(sid, job=key, kind="stop")
    assert [e.data["attempt"] for e in stops] == [1]
    assert stops[0].data["theta"] == pytest.approx(st["job"]["execution"]["theta_stop"])
    assert client.post("/api/stop").status_code == 200  # the pedal again: nothing moves, nothing new
    assert len(con.journal.events(sid, kind="stop")) == 1
    con.close()


def test_restart_resumes_where_it_stood(tmp_path: Path) -> None:
    con = make_console(tmp_path, speed=200.0)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    st = client.post("/api/sessions", json={"seed": 7, "popsize": 4}).json()
    sid = st["session"]["id"]
    for _ in range(5):  # a generation and a bit
        st = run_and_label(client, st)
    path = st["next"]["path"]
    client.post(path + "/run")
    executed = wait_phase(client, "label")["job"]["execution"]
    con.close()  # the server goes away with an executed, unlabelled rollout

    con2 = make_console(tmp_path, speed=200.0)
    client2 = TestClient(create_app(con2), base_url=LOCAL, headers=WRITE)
    st2 = client2.get("/api/state").json()
    assert (
        st2["session"]["id"] == sid and st2["session"]["rollouts"] == 5 and st2["session"]["generation"] == 1
    )
    assert st2["phase"] == "label" and st2["job"]["path"] == path
    assert st2["job"]["execution"] == executed
    st2 = client2.post(path + "/label", json={"label": "failed"}).json()
    assert st2["session"]["rollouts"] == 6
    # a crash in the middle of a rollout: run, then a new console without the old one closing
    nxt = st2["next"]["path"]
    con2.driver.prepare_time = 2000.0  # 10 s at speed 200: keep it moving to the start pose
    client2.post(nxt + "/run")
    wait_phase(client2, "preparing")
    con2.store.close()  # the console crashes: its process, and so its hold on the session, is gone
    con3 = make_console(tmp_path, speed=200.0)
    st3 = con3.state()
    assert st3["phase"] == "ready" and st3["next"]["path"] == nxt and "interrupted" in st3["next"]["note"]
    con2.close()
    con3.close()


def test_token_host_and_origin_checks(tmp_path: Path) -> None:
    con = make_console(tmp_path)
    guarded = TestClient(create_app(con, token="s3cret-token"), base_url="http://10.0.0.5:8765")
    assert guarded.get("/api/state").status_code == 401
    assert guarded.get("/").status_code == 401
    assert guarded.get("/static/htmx.min.js").status_code == 401
    assert guarded.get("/api/state", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
    assert guarded.get("/api/state", headers={"Authorization": "Bearer s3cret-token"}).status_code == 200
    r = guarded.get("/?token=s3cret-token", follow_redirects=False)
    assert r.status_code == 303 and "knitcap_token=s3cret-token" in r.headers["set-cookie"]
    assert r.headers["location"] == "/" and "httponly" in r.headers["set-cookie"].lower()
    assert "samesite=strict" in r.headers["set-cookie"].lower()
    guarded.cookies.set("knitcap_token", "s3cret-token")
    assert guarded.get("/api/state").status_code == 200
    open_app = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    assert open_app.get("/api/state").status_code == 200
    assert (
        open_app.get("/api/state", headers={"Host": "evil.example:8765"}).status_code == 403
    )  # DNS rebinding
    r = open_app.post("/api/sessions", json={}, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403  # a write from another origin
    assert open_app.post("/api/sessions", json={}, headers={"Origin": "http://127.0.0.1"}).status_code == 200
    # STOP stays open to any client (stopping is always safe; a foot pedal has no Origin)
    assert open_app.post("/api/stop", headers={"Origin": "http://evil.example"}).status_code == 200
    page = open_app.get("/").text
    assert "https://" not in page and "http://" not in page  # every asset is local
    assert "Zero-Clause BSD" in open_app.get("/static/htmx.min.js").text
    assert open_app.get("/static/..%2Fserver.py").status_code == 404
    con.close()


def test_openapi_documents_the_api(tmp_path: Path) -> None:
    con = make_console(tmp_path)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    paths = client.get("/openapi.json").json()["paths"]
    for p in (
        "/api/sessions",
        "/api/rollouts/{rid}/run",
        "/api/rollouts/{rid}/stop",
        "/api/rollouts/{rid}/label",
        "/api/stop",
        "/api/queue",
        "/api/evaluations",
        "/api/figures/{name}.svg",
        "/api/sessions/{sid}/export",
    ):
        assert p in paths, p
    assert client.get("/docs").status_code == 404  # Swagger UI would load a CDN
    bad = client.post("/api/sessions", json={"n_controls": 3})
    assert bad.status_code == 422
    bad = client.post("/api/sessions", json={"head": {"schema": "nope"}})  # malformed by the schema
    assert bad.status_code == 422 and any("schema" in e["loc"] for e in bad.json()["detail"])
    con.close()


def test_cli_refuses_a_public_host_without_token(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    r = subprocess.run(
        [sys.executable, "-m", "knitcap", "console", "--db", str(db), "--host", "0.0.0.0", "--no-token"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "needs a token" in r.stderr and "Traceback" not in r.stderr
    assert not db.exists()


def test_a_damaged_row_is_one_clear_error_and_the_store_is_left_as_it_is(tmp_path: Path) -> None:
    import sqlite3

    con = make_console(tmp_path)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    sid = client.post("/api/sessions", json={"seed": 3}).json()["session"]["id"]
    c = sqlite3.connect(tmp_path / "s.sqlite")
    c.execute("UPDATE sessions SET config = '{bad' WHERE id = ?", (sid,))
    c.commit()
    c.close()
    for path in ("/api/sessions", f"/api/sessions/{sid}", f"/api/sessions/{sid}/rollouts.csv"):
        r = client.get(path)
        assert r.status_code == 409, (path, r.text)
        assert "damaged" in r.json()["detail"] and "\n" not in r.json()["detail"]
    assert client.post(f"/api/sessions/{sid}/open").status_code == 409
    assert client.get("/api/state").status_code == 200  # the open session goes on
    con.close()
    # a console over that store refuses it at the start, and adds nothing to it
    before = (tmp_path / "s.sqlite").read_bytes()
    with pytest.raises(KnitcapError, match="damaged"):
        make_console(tmp_path)
    assert (tmp_path / "s.sqlite").read_bytes() == before


def test_a_damaged_journal_is_one_clear_error(tmp_path: Path) -> None:
    import sqlite3

    con = make_console(tmp_path)
    client = TestClient(create_app(con), base_url=LOCAL, headers=WRITE)
    st = client.post("/api/sessions", json={"seed": 3}).json()
    client.post(st["next"]["path"] + "/run")
    wait_phase(client, "label")  # executed, waiting for its label
    con.close()
    c = sqlite3.connect(tmp_path / "s.sqlite")
    c.execute("UPDATE console_events SET data = '{}' WHERE kind = 'executed'")
    c.commit()
    c.close()
    with pytest.raises(KnitcapError, match="journal") as err:
        make_console(tmp_path)
    assert "\n" not in str(err.value)
