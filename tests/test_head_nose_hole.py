"""The check for a nose hidden in a hole of the data (knitcap.head.nose_hole, issue 14 item 1):
the furthest hidden point on the holes' rays against a linear program (scipy's HiGHS), and the
check in the pipeline on the mannequin with holes over the nose, the lips and the cheek, in the
library and on the command line."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh
from knitcap.head.nose_hole import MAX_RANGE, furthest_hidden, nose_hole
from knitcap.head.pipeline import fit_head
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head

#: The margin (m) by which the reference problems are shrunk and grown: 100 times HiGHS's primal
#: feasibility tolerance (1e-7), within which its optimum may break a constraint.
EPS = 1e-5
unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: 0.2 < math.hypot(*v) <= 1.0)


def _frame(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    up = np.array([0.0, 0.0, 1.0]) - n[2] * n
    up /= np.linalg.norm(up)
    return n, up, np.cross(up, n)


def _lp_furthest(ray, start, n, up, fwd, slab, band, cap):
    """max f(t) = (start + t ray) . fwd over 0 <= t <= MAX_RANGE subject to |s| <= slab,
    |h| <= band, f <= cap, by linear programming (NaN when infeasible)."""
    s0, s1 = start @ n, ray @ n
    h0, h1 = start @ up, ray @ up
    f0, f1 = start @ fwd, ray @ fwd
    a_ub = [[s1], [-s1], [h1], [-h1], [f1]]
    b_ub = [slab - s0, slab + s0, band - h0, band + h0, cap - f0]
    res = linprog([-f1], A_ub=a_ub, b_ub=b_ub, bounds=[(0, MAX_RANGE)], method="highs")
    if res.status == 2:  # infeasible
        return math.nan
    assert res.status == 0, res.message
    return f0 + f1 * float(res.x[0])


@settings(max_examples=300, deadline=None)
@given(
    rays=st.lists(unit, min_size=1, max_size=6),
    start=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    normal=unit.filter(lambda v: abs(v[2]) < 0.9 * math.hypot(*v)),
    slab=st.floats(0.001, 0.02),
    band=st.floats(0.005, 0.05),
    cap=st.floats(-0.05, 0.1),
)
@example(  # a camera in the plane, 0.5 m ahead of and above the tip, its ray to the tip
    rays=[(0.0, -1.0, -1.0)], start=(0.0, 0.5, 0.5), normal=(1.0, 0.0, 0.0), slab=0.004, band=0.03, cap=0.045
)
def test_furthest_hidden_is_the_linear_programs_optimum(rays, start, normal, slab, band, cap):
    n, up, fwd = _frame(normal)
    r = np.array(rays, float)
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    a = np.array(start, float)
    got = furthest_hidden(r, a, n, up, fwd, slab=slab, band=band, cap=cap)
    # the LP's own feasibility tolerance blurs the boundary: compare with the optimum of the
    # problem shrunk and grown by EPS, which bound the exact one
    inner = [_lp_furthest(ray, a, n, up, fwd, slab - EPS, band - EPS, cap - EPS) for ray in r]
    outer = [_lp_furthest(ray, a, n, up, fwd, slab + EPS, band + EPS, cap + EPS) for ray in r]
    inner_best = max((w for w in inner if math.isfinite(w)), default=math.nan)
    outer_best = max((w for w in outer if math.isfinite(w)), default=math.nan)
    if math.isnan(outer_best):
        assert math.isnan(got)
    elif math.isfinite(inner_best):
        assert inner_best - 1e-6 <= got <= outer_best + 1e-6
    elif math.isfinite(got):  # on the boundary: either answer, but never beyond the grown problem
        assert got <= outer_best + 1e-6


def test_a_ray_in_the_plane_is_hidden_along_its_whole_length_in_the_band():
    # the camera in the symmetry plane, 1 m ahead of and 1 m above the tip, its ray to the tip: the
    # ray's points within the band reach from 30 mm below the tip's height (30 mm behind it) to 30 mm
    # above it (30 mm ahead)
    n, up, fwd = _frame((1.0, 0.0, 0.0))
    ray = np.array([[0.0, -1.0, -1.0]]) / math.sqrt(2)
    start = np.array([0.0, 1.0, 1.0])
    assert furthest_hidden(ray, start, n, up, fwd, slab=0.004, band=0.03, cap=0.045) == pytest.approx(0.03)
    # 50 mm further ahead, the ray passes 50 mm ahead of the tip at its height: 80 mm at the top of
    # the band, capped at 45; with a cap of 30 mm only the band's lower end is no further ahead
    ahead = np.array([0.0, 1.05, 1.0])
    assert furthest_hidden(ray, ahead, n, up, fwd, slab=0.004, band=0.03, cap=0.045) == pytest.approx(0.045)
    assert math.isnan(furthest_hidden(ray, ahead, n, up, fwd, slab=0.004, band=0.03, cap=0.019))
    # beside the plane by more than the slab, the ray hides none of it
    side = np.array([0.005, 1.0, 1.0])
    assert math.isnan(furthest_hidden(ray, side, n, up, fwd, slab=0.004, band=0.03, cap=0.045))


# ------------------------------------------------------------------------------------ the pipeline
@pytest.fixture(scope="module")
def scene():
    return render_scene(mannequin_mesh(table=True), yaw_deg=0.0, seed=1, head_truth=mannequin_head_model())


def _holed(scene, centre, radius):
    pts = scene.frame.points.copy()
    pts[np.linalg.norm(pts - centre, axis=-1) < radius] = np.nan
    return pts


def _places(truth):
    e = truth.ellipsoid
    tip = truth.nose_tip
    return {
        "nose": (tip, 0.015),
        "lips": (tip - 0.03 * e.w - 0.015 * e.v, 0.012),
        "cheek": (tip + 0.035 * e.u - 0.02 * e.v, 0.015),
        "forehead": (tip + 0.06 * e.w - 0.03 * e.v, 0.015),
    }


def test_a_clean_face_is_checked_and_kept(scene):
    head = fit_head(cloud_from_points(scene.frame.points, viewpoint=scene.frame.viewpoint))
    hole = head.extra["face"]["nose_hole"]
    assert hole["checked"] and not hole["nose_may_be_hidden"]
    assert json.loads(json.dumps(hole)) == hole  # the head file carries it


def test_a_hole_over_the_nose_is_recorded_and_refused_on_request_in_one_line(scene):
    centre, radius = _places(scene.head_truth)["nose"]
    pts = _holed(scene, centre, radius)
    pc = cloud_from_points(pts, viewpoint=scene.frame.viewpoint)
    # by default the fit is there, and the record says what the camera did not see: here the nose
    # found is off by more than the 10 mm target
    head = fit_head(pc)
    hole = head.extra["face"]["nose_hole"]
    assert hole["checked"] and hole["nose_may_be_hidden"] and hole["hidden_ahead_mm"] >= 15.0
    assert np.linalg.norm(head.nose_tip - scene.head_truth.nose_tip) > 0.010
    with pytest.raises(KnitcapError, match="the nose may be in a hole of the data") as err:
        fit_head(pc, refuse_hidden_nose=True)
    msg = str(err.value)
    assert "\n" not in msg and "--face-toward" in msg and "fuse several frames" in msg
    # the user's word that the face looks that way keeps it, and the record still says what was seen
    kept = fit_head(pc, face_toward=scene.head_truth.ellipsoid.v, refuse_hidden_nose=True)
    assert kept.extra["face"]["nose_hole"]["nose_may_be_hidden"]


@pytest.mark.parametrize("place", ["lips", "cheek", "forehead"])
def test_a_hole_beside_a_seen_nose_is_no_reason_to_refuse(scene, place):
    centre, radius = _places(scene.head_truth)[place]
    pts = _holed(scene, centre, radius)
    lost = np.count_nonzero(np.isfinite(scene.frame.points[..., 0])) - np.count_nonzero(
        np.isfinite(pts[..., 0])
    )
    assert lost > 30  # the hole is there
    head = fit_head(cloud_from_points(pts, viewpoint=scene.frame.viewpoint))
    hole = head.extra["face"]["nose_hole"]
    assert hole["checked"] and hole["n_holes"] >= 1 and not hole["nose_may_be_hidden"]
    assert np.linalg.norm(head.nose_tip - scene.head_truth.nose_tip) < 0.010


def test_the_check_needs_one_cameras_image(scene):
    # an unorganised cloud (no pixels) is not checked, and a hole there refuses nothing
    centre, radius = _places(scene.head_truth)["nose"]
    pts = _holed(scene, centre, radius).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pc = cloud_from_points(pts, viewpoint=scene.frame.viewpoint)
    seg = segment_head(pc.points, pc.viewpoint)
    r = nose_hole(
        pc.points, None, None, seg.head_index, pc.viewpoint, centre, [1.0, 0, 0], [0, 1.0, 0],
        rng=np.random.default_rng(0),
    )  # fmt: skip
    assert not r.checked and not r.nose_may_be_hidden


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, math.inf])
def test_an_impossible_distance_is_a_clear_error(scene, bad):
    with pytest.raises(KnitcapError, match="hidden-nose distance must be finite and > 0"):
        fit_head(cloud_from_points(scene.frame.points, viewpoint=scene.frame.viewpoint), max_hidden_ahead=bad)


def test_fit_head_warns_of_a_nose_in_a_hole_and_refuses_it_on_request(scene, tmp_path):
    centre, radius = _places(scene.head_truth)["nose"]
    cloud = tmp_path / "holed.npy"
    np.save(cloud, _holed(scene, centre, radius))  # organised: H x W x 3, NaN where no reading
    vp = ",".join(f"{x:.6f}" for x in scene.frame.viewpoint)
    base = [sys.executable, "-m", "knitcap", "fit-head", str(cloud), "--viewpoint", vp]
    warned = subprocess.run([*base, "--out", str(tmp_path / "w.json")], capture_output=True, text=True)
    assert warned.returncode == 0, warned.stderr
    assert "warning: the nose may be in a hole of the data" in warned.stderr
    assert "--refuse-hidden-nose" in warned.stderr
    saved = json.loads((tmp_path / "w.json").read_text())
    assert saved["face"]["nose_hole"]["nose_may_be_hidden"] is True
    ahead = saved["face"]["nose_hole"]["hidden_ahead_mm"]
    assert f"hidden up to {ahead:.0f} mm ahead" in warned.stdout  # the summary line says what was seen
    refused = subprocess.run(
        [*base, "--refuse-hidden-nose", "--out", str(tmp_path / "r.json")], capture_output=True, text=True
    )
    assert refused.returncode != 0 and "Traceback" not in refused.stderr
    lines = [x for x in refused.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "the nose may be in a hole of the data" in lines[0]
    assert not (tmp_path / "r.json").exists()
    v = ",".join(f"{x:.6f}" for x in scene.head_truth.ellipsoid.v)
    kept = subprocess.run(
        [*base, "--refuse-hidden-nose", "--face-toward", v, "--out", str(tmp_path / "k.json")],
        capture_output=True,
        text=True,
    )
    assert kept.returncode == 0, kept.stderr
    assert "the nose may be in a hole of the data" in kept.stderr
    assert json.loads((tmp_path / "k.json").read_text())["face"]["nose_hole"]["nose_may_be_hidden"] is True


def test_fusing_frames_fills_the_hole_as_the_refusal_advises():
    # three frames of the same head (noise seeds 1-3), the hole over the nose in one of them: the
    # fused cloud (a pixel kept where half its frames have a reading) sees the nose again
    from knitcap.head.fusion import fuse_frames

    frames = [
        render_scene(mannequin_mesh(table=True), yaw_deg=0.0, seed=k, head_truth=mannequin_head_model())
        for k in (1, 2, 3)
    ]
    truth = frames[0].head_truth
    centre, radius = _places(truth)["nose"]
    holed = _holed(frames[0], centre, radius)
    vp = frames[0].frame.viewpoint
    with pytest.raises(KnitcapError, match="the nose may be in a hole"):
        fit_head(cloud_from_points(holed, viewpoint=vp), refuse_hidden_nose=True)
    fused = fuse_frames([holed, frames[1].frame.points, frames[2].frame.points])
    head = fit_head(cloud_from_points(fused, viewpoint=vp), refuse_hidden_nose=True)
    assert not head.extra["face"]["nose_hole"]["nose_may_be_hidden"]
    assert np.linalg.norm(head.nose_tip - truth.nose_tip) < 0.010
