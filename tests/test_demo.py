"""``knitcap demo`` end to end on a small budget: every stage runs, the report states the evaluation
and the eye uncovering as rates with intervals, numbers.json holds the controls at full precision,
and what the report says of the example clip is what the simulation's state says (the full demo is
``make demo``)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_demo_writes_the_whole_report(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "knitcap", "demo", "--out", str(out), "--max-rollouts", "9",
         "--eval-trials", "3", "--uncover-trials", "2", "--workers", "1"],
        capture_output=True, text=True, timeout=1800, env={"MUJOCO_GL": "egl", "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert lines[-1] == f"report: {out / 'report.html'}"
    for stage in ("[1/6]", "[2/6]", "[3/6]", "[4/6]", "[5/6]", "[6/6]"):
        assert any(line.startswith(stage) for line in lines), stage
    numbers = json.loads((out / "numbers.json").read_text())
    assert 1.0 < numbers["rmsd_mm"] < 5.0  # the fit of §III on the rendered mannequin
    assert numbers["rollouts"] == 9 and numbers["generations"] == 1  # the budget of one generation
    ev = numbers["evaluation"]
    assert ev["trials"] == 3 and ev["success"]["n"] == 3 and len(ev["success"]["ci95"]) == 2
    assert sum(ev["counts"].values()) == 3
    # the controls at full precision, and the command that reproduces the rates carries them
    controls = numbers["learned_controls"]
    assert len(controls) == 6 and all(isinstance(x, float) for x in controls)
    md = (out / "report.md").read_text()
    assert ",".join(repr(x) for x in controls) in md and "knitcap study cloth-evaluate" in md
    # the uncovering claim is a rate; the example's description is the state's
    u = numbers["uncover"]
    assert u["success_when_needed"]["n"] == u["needed"] <= u["performed"] <= 2
    ex = numbers["uncover_example"]
    if ex["uncover_performed"]:
        said = "stayed on the head" if ex["on_head_after_uncover"] else "came off the head"
        assert said in md
        assert ex["uncover_success"] == (ex["on_head_after_uncover"] and ex["eye_coverage_after"] <= 0.1)
    html = (out / "report.html").read_text()
    for needle in (
        "Fig. 4",
        "Fig. 7",
        "Fig. 10",
        "Fig. 9",
        "Wilson",
        "Every number",
        "data:image/png;base64",
    ):
        assert needle in html, needle
    files = ["fig4-head-fit.png", "fig7-rmsd.png", "fig10-fig9-session.png", "final-rollout.gif"]
    files += ["report.md", "trajectory.ros.json", "demo.sqlite", "head.json", "true-head.json", "cloud.ply"]
    for name in files:
        assert (out / name).stat().st_size > 0, name
