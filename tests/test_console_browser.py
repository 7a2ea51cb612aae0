"""A real headless Chromium runs a whole console session against the sim driver (paper §VII-C).

Set up a session in the page, run a rollout, press STOP (the space bar), label it, finish a
generation, watch the reward figure (Fig. 10) update, restart the server, carry on. The sim driver
runs the toy world here (for speed; the same driver interface as the cloth world). Screenshots go
to test-artifacts/console/.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from console_live import CHROMIUM, FLAGS, console_cmd, free_port

from knitcap.learn.config import SURROGATES

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts" / "console"

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium is not installed")


def start_server(db: Path, port: int) -> subprocess.Popen[bytes]:
    cmd = console_cmd(db, port)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=dict(os.environ))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the console exited: {proc.stderr.read().decode() if proc.stderr else ''}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return proc
        except OSError:
            time.sleep(0.1)
    proc.kill()
    raise AssertionError("the console did not start listening within 30 s")


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def test_a_session_in_the_browser(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    if ARTIFACTS.exists():
        shutil.rmtree(ARTIFACTS)
    ARTIFACTS.mkdir(parents=True)
    db = tmp_path / "s.sqlite"
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    server = start_server(db, port)
    errors: list[str] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1050})
            page.set_default_timeout(20_000)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on(  # the page's Content-Security-Policy lets every part of it work
                "console", lambda m: "Content Security Policy" in m.text and errors.append(m.text)
            )
            page.on("request", lambda r: r.url.startswith(url) or errors.append(f"foreign request {r.url}"))
            page.goto(url)
            # set up
            page.wait_for_selector("#setup:not([hidden])")
            # the form comes from knitcap.learn.config: every learner, defaults as people write them
            page.wait_for_selector("#surrogate option", state="attached")
            learners = page.eval_on_selector_all("#surrogate option", "os => os.map(o => o.value)")
            assert learners == list(SURROGATES)
            assert page.get_attribute("input[name=sigma0]", "placeholder") == "pi/8"
            assert page.get_attribute("input[name=lambda_pre]", "placeholder") == "60"
            page.select_option("#surrogate", "failure-structure")
            assert page.is_visible("input[name=failure_pool]") and not page.is_visible(
                "input[name=lambda_pre]"
            )
            page.select_option("#surrogate", "preselect")
            page.fill("input[name=sigma0]", "pi/8")
            page.fill("input[name=popsize]", "4")
            page.fill("input[name=seed]", "5")
            page.screenshot(path=str(ARTIFACTS / "01-setup.png"))
            page.click("#create")
            page.wait_for_selector("#robot:not([hidden])")
            assert page.locator("#queue tbody tr").count() == 4
            session = page.evaluate("window.knitcapState().session")
            assert session["sigma0"] == pytest.approx(math.pi / 8) and session["surrogate"] == "preselect"

            def phase(name: str) -> None:
                page.wait_for_function(f"document.body.dataset.phase === '{name}'")

            # run a rollout and press STOP with the space bar while it moves
            page.click("#run")
            phase("running")
            page.wait_for_function("window.knitcapState().job.theta > 0.3")
            page.screenshot(path=str(ARTIFACTS / "02-running.png"))
            page.keyboard.press("Space")
            phase("label")
            job = page.evaluate("window.knitcapState().job")
            theta = job["execution"]["theta_stop"]
            assert job["execution"]["stopped"] and 0.3 < theta < 3.1
            assert "stopped at θ" in page.inner_text("#theta-text")
            assert page.is_disabled("#label-successful") and page.is_disabled("#label-perfect")
            page.screenshot(path=str(ARTIFACTS / "03-stopped.png"))
            page.click("#label-failed")
            page.wait_for_function("window.knitcapState().session.rollouts === 1")
            row = page.locator("#queue tbody tr").first.inner_text()
            assert "failed" in row and f"{theta:.3f}" in row
            reward_v = page.get_attribute("#fig-reward", "data-version")

            # finish the generation: label each by what the simulated robot did
            for k in range(2, 5):
                page.click("#run")
                phase("label")
                sim = page.evaluate("window.knitcapState().job.simulated.outcome")
                page.click(f"#label-{sim}")
                page.wait_for_function(f"window.knitcapState().session.rollouts === {k}")
            page.wait_for_function("window.knitcapState().session.generation === 1")
            assert "generation 1 finished" in page.inner_text("#message")
            page.wait_for_function(f"document.getElementById('fig-reward').dataset.version !== '{reward_v}'")
            page.wait_for_function(
                "document.getElementById('fig-reward').complete && "
                "document.getElementById('fig-reward').naturalWidth > 100"
            )
            assert "generation 2 queue" in page.inner_text("#queue-title")
            page.screenshot(path=str(ARTIFACTS / "04-generation-done.png"), full_page=True)

            # restart the server: the page carries on where it stood
            stop_server(server)
            page.wait_for_selector("#error:not([hidden])")  # the page notices the server is gone
            server = start_server(db, port)
            page.reload()
            page.wait_for_selector("#robot:not([hidden])")
            st = page.evaluate("window.knitcapState()")
            assert (
                st["session"]["rollouts"] == 4 and st["session"]["generation"] == 1 and st["phase"] == "ready"
            )
            page.click("#run")
            phase("label")
            page.click("#label-failed")
            page.wait_for_function("window.knitcapState().session.rollouts === 5")
            page.screenshot(path=str(ARTIFACTS / "05-after-restart.png"), full_page=True)
            browser.close()
    finally:
        stop_server(server)
    assert not errors, errors
