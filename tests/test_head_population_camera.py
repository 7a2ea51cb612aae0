"""The population study's camera spread (``study head-fit --population --camera-spread``): each
placement seen from its own camera, drawn apart from everything else, rendered from there, and
reported per camera bin."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from knitcap.studies.head_fit.cache import frame_key, key_of
from knitcap.studies.head_fit.population import (
    CAMERA_DISTANCE_M,
    CAMERA_DISTANCE_RANGE_M,
    CAMERA_ELEVATION_DEG,
    CAMERA_ELEVATION_RANGE_DEG,
    placements,
)
from knitcap.studies.head_fit.report import camera_table


def test_the_spread_draws_only_the_cameras_and_keeps_every_other_draw():
    plain = placements(3, 10, 2, 0, "report")
    spread = placements(3, 10, 2, 0, "report", camera_spread=True)
    assert all(p.default_camera for p in plain)
    for a, b in zip(plain, spread, strict=True):
        # the heads' yaws, positions and noise seeds are those of the run without the spread
        assert (a.index, a.yaw_deg, a.x, a.y, a.seed, a.away) == (
            b.index,
            b.yaw_deg,
            b.x,
            b.y,
            b.seed,
            b.away,
        )
        assert CAMERA_DISTANCE_RANGE_M[0] <= b.camera_distance_m <= CAMERA_DISTANCE_RANGE_M[1]
        assert CAMERA_ELEVATION_RANGE_DEG[0] <= b.camera_elevation_deg <= CAMERA_ELEVATION_RANGE_DEG[1]
    assert len({p.camera_distance_m for p in spread}) == len(spread)  # one camera each
    assert placements(3, 10, 2, 0, "report", camera_spread=True) == spread  # seeded
    other = placements(4, 10, 2, 0, "report", camera_spread=True)
    assert [p.camera_elevation_deg for p in other] != [p.camera_elevation_deg for p in spread]


def test_a_placement_seen_from_the_paper_s_camera_keeps_the_frame_key_it_had():
    pl = placements(0, 1, 0, 0, "report")[0]
    fields = {k: getattr(pl, k) for k in ("index", "yaw_deg", "x", "y", "seed", "away")}
    assert frame_key("s", pl, "kinect1", 0) == key_of("frame", "s", fields, "kinect1", 0)
    moved = dataclasses.replace(pl, camera_elevation_deg=30.0)
    assert frame_key("s", moved, "kinect1", 0) != frame_key("s", pl, "kinect1", 0)


def test_a_frame_is_rendered_from_the_placement_s_camera():
    from knitcap.studies.head_fit import trials as T
    from knitcap.studies.head_fit.subjects import MannequinSpec, mannequin_subject

    subject = mannequin_subject(MannequinSpec("m", 0.075, 0.1, 0.1, 0.02, 1.0, 0.0, 0.01, 0.0), seed=0)
    base = placements(0, 1, 0, 0, "report")[0]
    pl = dataclasses.replace(
        base, x=0.0, y=0.0, yaw_deg=0.0, camera_distance_m=1.2, camera_elevation_deg=32.0
    )
    frame, pts = T.render(subject, pl, "kinect1", 1, None)
    eye = frame.viewpoint
    # independent of the code: the camera stands 1.2 m from the table's centre, 32 degrees above it,
    # on the +y side the head faces at yaw 0
    assert np.linalg.norm(eye) == pytest.approx(1.2, abs=1e-9)
    assert math.degrees(math.asin(eye[2] / np.linalg.norm(eye))) == pytest.approx(32.0, abs=1e-9)
    assert eye[1] > 0 and abs(eye[0]) < 1e-9
    flat = pts[0].reshape(-1, 3)
    seen = flat[np.all(np.isfinite(flat), axis=1)]
    head = seen[np.linalg.norm(seen, axis=1) < 0.15]  # the head stands at the table's centre
    assert len(head) > 1000
    # seen from 1.2 m: its nearest point lies a head's radius (8-12 cm) nearer than the centre
    near = np.linalg.norm(head - eye, axis=1).min()
    assert 1.2 - 0.13 < near < 1.2 - 0.07


def _row(sensor, elevation, distance, away=False, refused=False, ratio=1.1, nose=2.0, heading=1.0, tilt=None):
    extra = {} if tilt is None else {"tilt_error_deg": tilt}
    return extra | {
        "sensor": sensor,
        "camera_elevation_deg": elevation,
        "camera_distance_m": distance,
        "away": away,
        "refused": refused,
        "ratio": ratio,
        "nose_error_mm": nose,
        "heading_error_deg": heading,
    }


def test_the_camera_table_counts_each_value_in_exactly_one_bin():
    rows = [
        _row("kinect1", 30.0, 0.7, ratio=1.0, tilt=-3.0),
        _row("kinect1", 40.0, 0.9, ratio=1.2, nose=12.0, tilt=14.0),  # 40 is the first bin's upper edge
        _row("kinect1", 59.0, 1.3, refused=True),
        _row("kinect1", 55.0, 1.0, away=True, refused=True),
        _row("d435", 45.0, 1.0, ratio=1.5, heading=6.0),
    ]
    lines = camera_table(rows, ["kinect1", "d435"])
    table = {
        tuple(c.strip() for c in ln.strip("|").split("|")[:2]): ln for ln in lines if ln.startswith("| ")
    }
    first = table[("kinect1", "elevation 30-40 deg")].strip("|").split("|")
    assert [c.strip() for c in first[2:]] == [
        "2", "1.100", "1.180", "1.200", "1/2", "0/2", "0/2", "0/0", "+5.5", "1/2"
    ]  # fmt: skip
    middle = table[("kinect1", "elevation 40-50 deg")].strip("|").split("|")
    assert middle[2].strip() == "0"  # 40 lies in the first bin only
    total = sum(
        int(table[("kinect1", f"elevation {lo:g}-{hi:g} deg")].split("|")[3])
        for lo, hi in ((30, 40), (40, 50), (50, 60))
    )
    assert total == 3  # the three faces, each in one bin
    last = table[("kinect1", "elevation 50-60 deg")].strip("|").split("|")
    assert [c.strip() for c in last[2:]] == ["1", "-", "-", "-", "0/0", "0/0", "1/1", "1/1", "-", "0/0"]
    far = table[("kinect1", "distance 1.1-1.3 m")].strip("|").split("|")
    assert far[2].strip() == "1" and far[8].strip() == "1/1"
    d = table[("d435", "elevation 40-50 deg")].strip("|").split("|")
    # a run without the tilt's column (before it was recorded): no tilt, none counted
    assert [c.strip() for c in d[2:]] == [
        "1", "1.500", "1.500", "1.500", "0/1", "1/1", "0/1", "0/0", "-", "0/0"
    ]  # fmt: skip


def test_the_cli_runs_a_small_population_with_the_camera_spread(tmp_path):
    out = tmp_path / "pop"
    args = [
        sys.executable, "-m", "knitcap", "study", "head-fit", "--population", "--camera-spread",
        "--mannequins", "1", "--no-scan", "--placements", "2", "--away", "0", "--sensors", "kinect1",
        "--generations", "5", "--max-generations", "5", "--workers", "1", "--no-cache", "--out", str(out),
    ]  # fmt: skip
    proc = subprocess.run(
        args,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    import csv

    rows = list(csv.DictReader((out / "population-trials.csv").open()))
    cams = {(float(r["camera_distance_m"]), float(r["camera_elevation_deg"])) for r in rows}
    assert len(cams) == 2 and (CAMERA_DISTANCE_M, CAMERA_ELEVATION_DEG) not in cams
    assert "By the camera's elevation and distance" in (out / "population.md").read_text()


def test_the_camera_spread_without_a_population_is_a_one_line_error(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "knitcap",
            "study",
            "head-fit",
            "--camera-spread",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--camera-spread is only used with --population or --calibrate" in lines[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "x").exists()
