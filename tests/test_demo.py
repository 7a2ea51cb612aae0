"""``knitcap demo`` end to end on a small learning budget: every stage runs and the report holds
what a reader of the paper expects (the full demo is ``make demo``)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_demo_writes_the_whole_report(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "knitcap", "demo", "--out", str(out), "--max-rollouts", "9"],
        capture_output=True, text=True, timeout=900, env={"MUJOCO_GL": "egl", "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert lines[-1] == f"report: {out / 'report.html'}"
    for stage in ("[1/6]", "[2/6]", "[3/6]", "[4/6]", "[5/6]", "[6/6]"):
        assert any(line.startswith(stage) for line in lines), stage
    numbers = json.loads((out / "numbers.json").read_text())
    assert 1.0 < numbers["rmsd_mm"] < 5.0  # the fit of §III on the rendered mannequin
    assert numbers["rollouts"] == 9  # the budget ran out or the stop rule fired after one generation
    assert numbers["eval_perfect"] + numbers["eval_successful"] + numbers["eval_failed"] == 10
    html = (out / "report.html").read_text()
    for needle in (
        "Fig. 4",
        "Fig. 7",
        "Fig. 10",
        "Fig. 9",
        "eye coverage",
        "Every number",
        "data:image/png;base64",
    ):
        assert needle in html, needle
    files = ["fig4-head-fit.png", "fig7-rmsd.png", "fig10-fig9-session.png", "final-rollout.gif"]
    files += ["report.md", "trajectory.ros.json", "demo.sqlite", "head.json", "cloud.ply"]
    for name in files:
        assert (out / name).stat().st_size > 0, name
