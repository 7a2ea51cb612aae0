"""``knitcap trajectory`` end to end in a subprocess: outputs, and bad input as one line + exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from knitcap.head.model import HeadModel, save_head


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=120
    )


@pytest.fixture()
def head(tmp_path: Path) -> Path:
    path = tmp_path / "head.json"
    save_head(HeadModel.from_semi_axes(0.075, 0.10, 0.10, frame_id="robot_base"), path)
    return path


def test_trajectory_json_and_plot(tmp_path, head):
    out, png = tmp_path / "t.json", tmp_path / "t.png"
    r = run(
        "trajectory",
        "--head",
        str(head),
        "--controls",
        "0.9,0.8,0.7,0.7,0.8,0.9",
        "--samples",
        "20",
        "--out",
        str(out),
        "--plot",
        str(png),
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["schema"] == "knitcap.trajectory/1" and doc["frame_id"] == "robot_base"
    assert len(doc["samples"]) == 20
    assert set(doc["samples"][0]["left"]) == {"position", "o", "p", "n", "quaternion_xyzw"}
    assert png.stat().st_size > 10_000


def test_help_on_every_subcommand():
    for args in (["--help"], ["trajectory", "--help"], ["study", "--help"]):
        r = run(*args)
        assert r.returncode == 0 and "Usage" in r.stdout


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "controls, head_text, needle",
    [
        ("0.9,nan,0.7,0.7", None, "finite"),
        ("0.9,0.8,0.7", None, "N >= 4"),
        ("0.9,0.8,0.7,1.8", None, "outside [0, pi/2]"),
        (
            "0.9,0.8,0.7,0.7",
            '{"schema": "knitcap.head/1", "center": [0,0,0], "rotation": [[1,0,0],[0,1,0],[0,0,1]], '
            '"semi_axes": [0.1, 0, 0.1]}',
            "semi-axes must be > 0",
        ),
        ("0.9,0.8,0.7,0.7", "{not json", "not valid JSON"),
        ("0.9,0.8,0.7,0.7", '{"schema": "someone.else/3"}', "schema"),
        ("0.9,0.8,0.7,0.7", '{"schema": "knitcap.head/1", "center": [0,0]}', "missing"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, head, controls, head_text, needle):
    head_path = head if head_text is None else write(tmp_path, head_text)
    r = run("trajectory", "--head", str(head_path), "--controls", controls, "--out", str(tmp_path / "t.json"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "t.json").exists()
