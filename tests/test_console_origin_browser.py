"""No web page but the console's own can drive the robot; any page can STOP it (issue 12, paper §VII-C).

A real headless Chromium opens three hostile contexts against a live console (``knitcap console``,
the sim driver on the toy world): a page on another origin (a second local HTTP server), a
sandboxed iframe in it (``Origin: null``, srcdoc) and a ``file://`` page. Each tries run, open,
evaluation and a new session while the robot is ready, then label and retry while a rollout waits
for its label, each through a ``no-cors`` fetch (a simple request that reaches the server), a CORS
fetch that forges ``X-Knitcap-Request`` (the browser's preflight is never granted) and form posts
(urlencoded, and text/plain shaped like JSON). The journal and the console's state show that
nothing happened, the access log that the requests did reach the console and were refused; then a
STOP from each context (fetch, and a form post) stops a moving rollout.
"""

from __future__ import annotations

import functools
import http.server
import threading
from pathlib import Path

import pytest
from console_live import CHROMIUM, FLAGS, LiveConsole

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium is not installed")

ATTACK_PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>not the console</title></head>
<body><h1>a page that is not the console</h1>
<iframe id="box" sandbox="allow-scripts allow-forms" srcdoc="<!doctype html><body>sandboxed</body>"></iframe>
</body></html>"""

# Every way a page can send a POST: a no-cors fetch (no preflight), a CORS fetch forging the write
# header (preflighted), form posts (urlencoded; text/plain shaped like JSON).
ATTACK = """async ({base, targets}) => {
  const sent = [];
  async function form(url, body, enctype) {
    await new Promise((resolve) => {
      const name = "sink" + Math.random().toString(36).slice(2);
      const frame = document.createElement("iframe");
      frame.name = name; frame.style.display = "none";
      document.body.appendChild(frame);
      frame.onload = () => resolve();
      const f = document.createElement("form");
      f.method = "POST"; f.action = url; f.target = name; f.enctype = enctype;
      const input = document.createElement("input");
      input.type = "hidden";
      if (body) {  // text/plain sends name=value: {"label":"failed","pad":"="}
        const j = JSON.stringify(body); input.name = j.slice(0, -1) + ',"pad":"'; input.value = '"}';
      } else { input.name = "x"; input.value = "1"; }
      f.appendChild(input); document.body.appendChild(f); f.submit();
      setTimeout(resolve, 4000);
    });
  }
  for (const [path, body] of targets) {
    const url = base + path;
    const text = body ? JSON.stringify(body) : undefined;
    try {
      await fetch(url, {method: "POST", mode: "no-cors", credentials: "include",
                        headers: {"Content-Type": "text/plain"}, body: text});
      sent.push("no-cors " + path);
    } catch (e) { sent.push("no-cors failed " + path + " " + e); }
    try {
      await fetch(url, {method: "POST", credentials: "include",
                        headers: {"Content-Type": "application/json", "X-Knitcap-Request": "1"}, body: text});
      sent.push("cors ANSWERED " + path);
    } catch (e) { sent.push("cors blocked " + path); }
    await form(url, body, "application/x-www-form-urlencoded");
    await form(url, body, "text/plain");
  }
  return sent;
}"""
STOP_FETCH = """async (base) => {
  await fetch(base + "/api/stop", {method: "POST", mode: "no-cors"});
  return true;
}"""
STOP_FORM = """(base) => {
  const f = document.createElement("form");
  f.method = "POST"; f.action = base + "/api/stop"; f.target = "stopsink";
  const frame = document.createElement("iframe"); frame.name = "stopsink";
  document.body.appendChild(frame); document.body.appendChild(f); f.submit();
  return true;
}"""


def serve_folder(folder: Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


def test_no_other_page_can_drive_the_robot_but_any_can_stop_it(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    site = tmp_path / "site"
    site.mkdir()
    (site / "attack.html").write_text(ATTACK_PAGE)
    (tmp_path / "local.html").write_text(ATTACK_PAGE.replace('<iframe id="box"', '<iframe id="unused"'))
    other, other_url = serve_folder(site)
    con = LiveConsole(tmp_path / "s.sqlite", speed=4.0, duration=40.0)
    try:
        st = con.client.post("/api/sessions", json={"seed": 11, "popsize": 6}).json()
        sid = st["session"]["id"]
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            ctx = browser.new_context()
            ctx.set_default_timeout(60_000)
            page = ctx.new_page()
            page.goto(f"{other_url}/attack.html")
            sandboxed = next(f for f in page.frames if f != page.main_frame)
            assert sandboxed.evaluate("() => self.origin") == "null"
            local = ctx.new_page()
            local.goto((tmp_path / "local.html").as_uri())
            contexts = {
                "other origin": page.main_frame,
                "sandboxed iframe": sandboxed,
                "file page": local.main_frame,
            }

            def attack(targets: list[tuple[str, object]]) -> None:
                before_events, before = con.events(), con.state()
                before_seen = len(con.requests())
                for name, frame in contexts.items():
                    sent = frame.evaluate(ATTACK, {"base": con.url, "targets": targets})
                    assert not any("ANSWERED" in s for s in sent), (name, sent)
                after = con.state()
                assert con.events() == before_events  # the journal: nothing happened
                assert after["version"] == before["version"] and after["phase"] == before["phase"]
                assert after["session"]["rollouts"] == before["session"]["rollouts"]
                seen = con.requests()[before_seen:]
                posts = [(path, status) for method, path, status in seen if method == "POST"]
                # every simple request and form post reached the console and was refused with 403
                assert len(posts) == 3 * len(contexts) * len(targets), posts
                assert {s for _, s in posts} == {403}, posts
                assert {s for m, _, s in seen if m == "OPTIONS"} <= {405}  # preflights never granted

            # the robot is ready: run, open, evaluation, a new session, export
            rid = st["next"]["rollout_id"]
            attack(
                [
                    (f"/api/rollouts/{rid}/run", None),
                    (f"/api/sessions/{sid}/open", None),
                    ("/api/evaluations", {"trials": 10, "policy": "mean"}),
                    ("/api/sessions", {"surrogate": "none"}),
                    (f"/api/sessions/{sid}/export", None),
                ]
            )
            assert len(con.client.get("/api/sessions").json()) == 1
            # a rollout waits for its label: label, retry, evaluation
            con.client.post(f"/api/rollouts/{rid}/run")
            con.wait_phase("running")
            con.client.post("/api/stop")
            st = con.wait_phase("label")
            attack(
                [
                    (f"/api/rollouts/{rid}/label", {"label": "failed"}),
                    (f"/api/rollouts/{rid}/retry", None),
                    ("/api/evaluations", {"trials": 10, "policy": "mean"}),
                    ("/api/evaluations/1/close", None),
                ]
            )
            con.client.post(f"/api/rollouts/{rid}/label", json={"label": "failed"})

            # STOP from any of them stops a moving rollout (a foot pedal has no Origin)
            stops = [(name, frame, STOP_FETCH) for name, frame in contexts.items()]
            stops.append(("other origin, form post", page.main_frame, STOP_FORM))
            for name, frame, script in stops:
                st = con.state()
                path = st["next"]["path"]
                assert con.client.post(path + "/run").status_code == 200
                st = con.wait_phase("running")
                frame.evaluate(script, con.url)
                st = con.wait_phase("label", timeout=20)
                ex = st["job"]["execution"]
                assert ex["stopped"] and ex["theta_stop"] is not None and ex["theta_stop"] < 3.1, name
                key = st["job"]["key"]
                assert any(job == key and kind == "stop" for job, kind, _ in con.events()), name
                assert con.client.post(path + "/label", json={"label": "failed"}).status_code == 200
            browser.close()
        counts = con.status_counts()
        print(f"\nbrowser probes of the console: {dict(sorted(counts.items()))}")
    finally:
        con.close()
        other.shutdown()
