"""--face-toward is the user's word that the face is there (issue 14, item 1): a face whose nose is
lost in a hole of the data is refused without it, saying both possible reasons, and fitted with
it below the face model's threshold (method "toward"); in the library and on the command line."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import knitcap.head.face as face_mod
from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points, write_cloud
from knitcap.head.face import default_face_model, face_candidates, find_face
from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh
from knitcap.head.pipeline import fit_head
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head

#: A hole of this radius (m) about the true nose tip: the sensor lost the whole nose. The
#: mannequin's nose stands 20 mm out; with 20 mm the face was still found (0.39-0.87), with 25 and
#: 30 mm it was refused on all of three placements tried.
HOLE = 0.03


@pytest.fixture(scope="module")
def holed():
    """A Kinect v1 frame of the mannequin facing the camera, every reading within HOLE of the true
    nose tip removed (an organised cloud: the hole is pixels without a reading)."""
    scene = render_scene(mannequin_mesh(table=True), yaw_deg=0.0, seed=1, head_truth=mannequin_head_model())
    pts = scene.frame.points.copy()
    lost = np.linalg.norm(pts - scene.head_truth.nose_tip, axis=-1) < HOLE
    assert lost.sum() > 100  # the nose's readings are gone
    pts[lost] = np.nan
    return pts, scene


def _heading_deg(v_fit, v_true):
    a = math.atan2(v_fit[1], v_fit[0]) - math.atan2(v_true[1], v_true[0])
    return abs(math.degrees((a + math.pi) % (2 * math.pi) - math.pi))


def test_a_face_whose_nose_is_in_a_hole_is_refused_saying_both_reasons(holed):
    pts, scene = holed
    with pytest.raises(KnitcapError, match="turned away or its face is not in the data") as err:
        fit_head(cloud_from_points(pts, viewpoint=scene.frame.viewpoint))
    assert "--face-toward" in str(err.value) and "\n" not in str(err.value)


def test_face_toward_fits_it_below_the_threshold_and_says_so(holed):
    pts, scene = holed
    truth = scene.head_truth
    head = fit_head(cloud_from_points(pts, viewpoint=scene.frame.viewpoint), face_toward=truth.ellipsoid.v)
    face = head.extra["face"]
    assert face["method"] == "toward"
    assert face["confidence"] < default_face_model().min_confidence
    # the face's direction and the head's size come from the rest of the head, not the lost nose
    assert _heading_deg(head.ellipsoid.v, truth.ellipsoid.v) < 5.0
    assert head.ellipsoid.a == pytest.approx(0.075, abs=0.008)
    assert head.ellipsoid.b == pytest.approx(0.10, abs=0.012)
    assert np.linalg.norm(head.ellipsoid.center - truth.ellipsoid.center) < 0.02


def test_face_toward_refuses_only_where_no_axis_about_it_has_a_nose(holed, monkeypatch):
    pts, scene = holed
    pc = cloud_from_points(pts, viewpoint=scene.frame.viewpoint)
    head_pts = pc.points[segment_head(pc.points, pc.viewpoint).head_index]
    cands = face_candidates(head_pts, pc.viewpoint, face_toward=scene.head_truth.ellipsoid.v)
    flat = [dataclasses.replace(c, cues={**c.cues, "ridge": -0.01}) for c in cands]
    monkeypatch.setattr(face_mod, "face_candidates", lambda *a, **k: flat)
    with pytest.raises(KnitcapError, match="no face in the given --face-toward direction") as err:
        find_face(head_pts, pc.viewpoint, face_toward=scene.head_truth.ellipsoid.v)
    assert "turned away" not in str(err.value)


def test_on_the_command_line_in_a_subprocess(holed, tmp_path):
    pts, scene = holed
    cloud = tmp_path / "holed.pcd"
    write_cloud(cloud, pts, viewpoint=scene.frame.viewpoint)

    def fit(*extra: str) -> subprocess.CompletedProcess:
        out = str(tmp_path / "h.json")
        return subprocess.run(
            [sys.executable, "-m", "knitcap", "fit-head", str(cloud), "--out", out, *extra],
            capture_output=True,
            text=True,
            timeout=300,
        )

    r = fit()
    assert r.returncode != 0 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "its face is not in the data" in lines[0], r.stderr
    assert not (tmp_path / "h.json").exists()
    v = scene.head_truth.ellipsoid.v
    r = fit("--face-toward", f"{v[0]:.6f},{v[1]:.6f},{v[2]:.6f}")
    assert r.returncode == 0, r.stderr
    assert "taken on the word of --face-toward" in r.stderr and "Traceback" not in r.stderr
    head = json.loads((tmp_path / "h.json").read_text())
    assert head["face"]["method"] == "toward"
