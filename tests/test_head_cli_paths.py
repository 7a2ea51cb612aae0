"""The whole camera-to-robot path on the command line (issue 14, items 5 and 6), and every number
flag of render-depth, fit-head and trajectory checked at the edge (issue 12), in subprocesses."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bag")
    r = run(
        "render-depth",
        "--mannequin",
        "--sensor",
        "d435",
        "--frames",
        "3",
        "--yaw",
        "8",
        "--head-position",
        "0.05,0.02,0",
        "--out",
        str(d / "rec.mcap"),
    )
    assert r.returncode == 0, r.stderr
    return d / "rec" / "rec.mcap"


def test_bag_to_head_in_the_base_frame_to_trajectories(bag, tmp_path, capsys):
    from knitcap.cli import main

    ext = Path(str(bag) + ".camera2world.json")
    doc = json.loads(ext.read_text())
    assert doc["parent_frame"] == "world" and doc["child_frame"] == "camera_depth_optical_frame"
    # the robot's base: the "world" of the render, renamed, as a hand-eye calibration would give it
    doc["parent_frame"] = "base_link"
    cam2base = tmp_path / "cam2base.json"
    cam2base.write_text(
        json.dumps({k: doc[k] for k in ("parent_frame", "child_frame", "translation", "quaternion_xyzw")})
    )
    head = tmp_path / "head.json"
    r = run(
        "fit-head",
        str(bag),
        "--topic",
        "/camera/depth/points",
        "--frames",
        "0:3",
        "--extrinsics",
        str(cam2base),
        "--out",
        str(head),
        "--plot",
        str(tmp_path / "fit.png"),
    )
    assert r.returncode == 0, r.stderr
    data = json.loads(head.read_text())
    assert data["frame_id"] == "base_link" and data["units"] == "m"
    assert data["camera2base"]["parent_frame"] == "base_link"
    assert data["fit"]["source"].endswith("(3 frames fused)")
    truth = json.loads(Path(str(bag) + ".truth.json").read_text())["head"]
    assert np.linalg.norm(np.array(data["center"]) - truth["center"]) < 0.02
    assert np.linalg.norm(np.array(data["nose_tip"]) - truth["nose_tip"]) < 0.01
    assert data["face"]["confidence"] > 0.5
    assert (tmp_path / "fit.png").stat().st_size > 10_000
    for fmt, suffix in (("json", ".json"), ("csv", ".csv"), ("npz", ".npz"), ("ros", ".ros.json")):
        out = tmp_path / f"t{suffix}"
        args = ["trajectory", "--head", str(head), "--controls", "0.9,0.8,0.7,0.7,0.8,0.9", "--samples", "10"]
        assert main([*args, "--format", fmt, "--out", str(out)]) == 0
        if fmt == "npz":
            assert str(np.load(out)["frame_id"]) == "base_link"
        else:
            assert "base_link" in out.read_text()
        assert "frame base_link" in capsys.readouterr().out


def test_depth_png_with_camera_info_and_extrinsics(tmp_path, capsys):
    from knitcap.cli import main

    png = tmp_path / "d.png"
    assert main(["render-depth", "--mannequin", "--sensor", "kinect2", "--out", str(png)]) == 0
    assert main(["fit-head", str(png), "--out", str(tmp_path / "h.json")]) == 2
    err = capsys.readouterr().err
    assert "optical frame" in err and "--extrinsics" in err
    r = run(
        "fit-head",
        str(png),
        "--camera-info",
        str(png) + ".camera_info.json",
        "--extrinsics",
        str(png) + ".camera2world.json",
        "--out",
        str(tmp_path / "h.json"),
    )
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "h.json").read_text())
    assert data["frame_id"] == "world"
    assert np.linalg.norm(np.array(data["center"])) < 0.02


BAD = [
    (["render-depth", "--mannequin", "--scale", "1000"], "not those of a human head"),
    (["render-depth", "--mannequin", "--scale", "nan"], "--scale must be a finite number"),
    (["render-depth", "--mannequin", "--scale", "-1"], "--scale must lie in (0, 10000]"),
    (["render-depth", "--mannequin", "--yaw", "inf"], "--yaw must be a finite number"),
    (["render-depth", "--mannequin", "--seed", "-1"], "--seed must be an integer in [0, 4294967295]"),
    (["render-depth", "--mannequin", "--distance", "-1"], "--distance must lie in (0, 10]"),
    (["render-depth", "--mannequin", "--elevation", "95"], "--elevation must lie in [-89, 89]"),
    (["render-depth", "--mannequin", "--frames", "100000"], "--frames must be an integer in [1, 300]"),
    (["render-depth", "--mannequin", "--sensor", "kinect9"], "sensor must be one of"),
    (["render-depth", "--mannequin", "--head-position", "1e9,0,0"], "within +-100 m"),
    (["fit-head", "C", "--max-points", "-1"], "--max-points must be an integer in [50, 1000000]"),
    (["fit-head", "C", "--max-points", "100000000"], "--max-points must be an integer in [50, 1000000]"),
    (["fit-head", "C", "--generations", "100000"], "--generations must be an integer in [1, 1000]"),
    (["fit-head", "C", "--popsize", "1"], "--popsize must be an integer in [2, 1000]"),
    (["fit-head", "C", "--seed", "4294967296"], "--seed must be an integer in [0, 4294967295]"),
    (["fit-head", "C", "--face-toward", "0,0,0"], "non-zero direction"),
    (["fit-head", "C", "--face-toward", "nan,1,0"], "finite"),
    (["fit-head", "C", "--viewpoint", "1,2"], "3 comma-separated"),
    (["fit-head", "C", "--frames", "0:100000"], "--frames L must be an integer in"),
    (["fit-head", "C", "--frame-id", "my frame"], "no spaces"),
    (["fit-head", "C", "--topic", "/x"], "for ROS bags"),
    (["fit-head", "C", "--units", "inch"], "--units must be one of m, mm"),
    (
        ["trajectory", "--head", "H", "--controls", "0.9,0.8,0.7,0.7", "--samples", "100000000"],
        "--samples must be an integer in [2, 100000]",
    ),
    (
        ["trajectory", "--head", "H", "--controls", "0.9,0.8,0.7,0.7", "--duration", "inf"],
        "--duration must be a finite",
    ),
    (
        ["trajectory", "--head", "H", "--controls", "0.9,0.8,0.7,0.7", "--delta", "-0.1"],
        "--delta must lie in [0, 0.2)",
    ),
    (
        ["trajectory", "--head", "H", "--controls", "0.9,0.8,0.7,0.7", "--ros-version", "3"],
        "--ros-version must be one of 1, 2",
    ),
    (["trajectory", "--head", "H", "--controls", ",".join(["0.5"] * 5000)], "--controls must have at most"),
]


def _files(tmp_path):
    from knitcap.head.cloud_io import write_cloud
    from knitcap.head.model import HeadModel, save_head

    cloud, head = tmp_path / "c.ply", tmp_path / "h.json"
    write_cloud(cloud, np.random.default_rng(0).normal(size=(500, 3)))
    save_head(HeadModel.from_semi_axes(0.075, 0.1, 0.1), head)
    return cloud, head


def _args(args, cloud, head, tmp_path):
    args = [str(cloud) if a == "C" else str(head) if a == "H" else a for a in args]
    return [*args, "--out", str(tmp_path / ("o.ply" if args[0] == "render-depth" else "out.json"))]


@pytest.mark.parametrize(("args", "needle"), BAD, ids=[" ".join(a[:1] + a[2:4]) for a, _ in BAD])
def test_bad_numbers_are_one_line_errors_naming_the_bound(tmp_path, capsys, args, needle):
    from knitcap.cli import main

    cloud, head = _files(tmp_path)
    before = cloud.read_bytes(), head.read_bytes()
    assert main(_args(args, cloud, head, tmp_path)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("knitcap: error:") and needle in lines[0], lines
    assert (cloud.read_bytes(), head.read_bytes()) == before
    assert not (tmp_path / "out.json").exists() and not (tmp_path / "o.ply").exists()


@pytest.mark.parametrize("k", [0, 10, 22])
def test_bad_numbers_in_a_subprocess(tmp_path, k):
    """The same error path against the installed libraries, in a fresh interpreter."""
    args, needle = BAD[k]
    cloud, head = _files(tmp_path)
    r = run(*_args(args, cloud, head, tmp_path))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr
