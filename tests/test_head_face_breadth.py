"""The head's breadth axis and the gate it makes (issue 14, item 1): the face's symmetry plane lies
across the head's breadth, so a nose-like candidate whose plane does not (an ear or a cheek of a
head turned 90-135 degrees) is not the face. The axis against the spheroids it was drawn from, the
gate by hand, and the calibration's rule that the threshold is set without it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import knitcap.head.face as face_mod
from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.face import (
    BREADTH_GATE_DEG,
    breadth_deviation_deg,
    choose_candidate,
    default_face_model,
    face_candidates,
    find_face,
    head_breadth_axis,
)
from knitcap.head.mannequin import mannequin_mesh
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head


def _cap(a, b, yaw, centre, n=3000, noise=0.0, seed=0):
    """Points on the upper half of the spheroid (a across, b = c), turned by ``yaw`` about +z."""
    rng = np.random.default_rng(seed)
    t = np.arccos(rng.uniform(0.0, 1.0, n))  # polar angle from +z, upper half
    f = rng.uniform(0.0, 2 * math.pi, n)
    local = np.stack([a * np.sin(t) * np.cos(f), b * np.sin(t) * np.sin(f), b * np.cos(t)], axis=1)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pts = local @ rot.T + centre
    return pts + rng.normal(0.0, noise, pts.shape) if noise else pts


#: The camera's offset from the head's centre: 0.85 m away, 45 degrees above.
ABOVE = np.array([0.0, -0.6, 0.6])


def _axis_error_deg(found, yaw):
    d = (found - yaw) % math.pi
    return math.degrees(min(d, math.pi - d))


@settings(max_examples=40, deadline=None)
@given(
    yaw=st.floats(0.0, 2 * math.pi),
    ratio=st.floats(0.70, 0.88),
    b=st.floats(0.085, 0.11),
    cx=st.floats(-0.2, 0.2),
    cy=st.floats(-0.2, 0.2),
)
def test_the_breadth_axis_of_a_spheroid_is_its_short_axis(yaw, ratio, b, cx, cy):
    centre = np.array([cx, cy, 0.1])
    pts = _cap(ratio * b, b, yaw, centre)
    found = head_breadth_axis(pts, centre + ABOVE)
    assert found is not None and 0.0 <= found < math.pi
    assert _axis_error_deg(found, yaw) < 0.5


def test_with_sensor_noise_it_stays_within_a_few_degrees():
    centre = np.array([0.05, -0.02, 0.1])
    errs = []
    for k, yaw in enumerate(np.linspace(0.0, 3.0, 7)):
        pts = _cap(0.075, 0.095, yaw, centre, noise=0.002, seed=k)
        errs.append(_axis_error_deg(head_breadth_axis(pts, centre + ABOVE), yaw))
    assert max(errs) < 4.0


def test_it_says_nothing_where_the_top_cannot_tell():
    centre = np.array([0.0, 0.0, 0.1])
    above = centre + ABOVE
    assert head_breadth_axis(_cap(0.075, 0.095, 0.3, centre), None) is None  # no camera
    assert head_breadth_axis(_cap(0.094, 0.095, 0.3, centre), above) is None  # a round top
    assert head_breadth_axis(_cap(0.075, 0.095, 0.3, centre)[:150], above) is None  # too few points
    level = centre + np.array([0.0, -0.9, 0.1])  # level with the top of the head: the top is not seen
    assert head_breadth_axis(_cap(0.075, 0.095, 0.3, centre), level) is None


def test_breadth_deviation_by_hand():
    # a face looking along +y has its plane's normal along x: across a breadth along x, 0 degrees
    assert breadth_deviation_deg(math.pi / 2, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert breadth_deviation_deg(math.pi / 2, math.pi) == pytest.approx(0.0, abs=1e-9)  # an axis, mod pi
    assert breadth_deviation_deg(0.0, 0.0) == pytest.approx(90.0)  # the face along the breadth
    assert breadth_deviation_deg(math.radians(120.0), 0.0) == pytest.approx(30.0)
    assert math.isnan(breadth_deviation_deg(0.3, None))


@pytest.fixture(scope="module")
def mannequin():
    return mannequin_mesh(table=True)


@pytest.mark.parametrize(("yaw", "sensor"), [(20.0, "kinect1"), (-15.0, "d435"), (160.0, "kinect2")])
def test_the_rendered_head_s_breadth_is_its_true_one(mannequin, yaw, sensor):
    f = render_scene(mannequin, yaw_deg=yaw, seed=3, sensor=sensor).frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    head = pc.points[segment_head(pc.points, pc.viewpoint).head_index]
    found = head_breadth_axis(head, pc.viewpoint)
    u = f.mesh2world[:3, 0]  # the mannequin's breadth is its x axis
    assert found is not None and _axis_error_deg(found, math.atan2(u[1], u[0])) < 10.0


def test_the_gate_by_hand():
    fm = default_face_model()
    logits, ridge, ncc = [3.0, 1.0, 0.5], [0.01, 0.01, 0.01], [0.5, 0.5, 0.5]
    k, _, _ = choose_candidate(logits, ridge, ncc, fm, [BREADTH_GATE_DEG + 1.0, 10.0, 5.0])
    assert k == 1  # the favourite lies along the breadth: vetoed
    k, _, conf = choose_candidate(logits, ridge, ncc, fm, [np.nan, 10.0, 5.0])
    assert k == 0 and conf[0] > 0  # NaN: not judged
    k, _, conf = choose_candidate(logits, ridge, ncc, fm, [BREADTH_GATE_DEG] * 3)
    assert k == 0  # at the gate, still the face
    k, _, conf = choose_candidate(logits, ridge, ncc, fm, [80.0] * 3)
    assert k == -1 and not np.any(conf)


def test_a_head_whose_noses_all_lie_along_its_breadth_is_refused_saying_so(mannequin, monkeypatch):
    f = render_scene(mannequin, yaw_deg=0.0, seed=1).frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    pts = pc.points[segment_head(pc.points, pc.viewpoint).head_index]
    cands = face_candidates(pts, pc.viewpoint)
    assert all(c.breadth_deg < 20.0 for c in cands[:1])  # the face found is across the breadth
    along = [dataclasses.replace(c, breadth_deg=85.0) for c in cands]
    monkeypatch.setattr(face_mod, "face_candidates", lambda *a, **k: along)
    with pytest.raises(KnitcapError, match="across the head's breadth") as err:
        find_face(pts, pc.viewpoint)
    assert "turned away" in str(err.value) and "\n" not in str(err.value)


def test_the_threshold_is_set_without_the_gate_and_the_decisions_apply_it():
    """fit_face_model ignores breadth_deg (the gate is a veto on top of the threshold); decide_frames
    applies it as find_face does."""
    from test_head_face import _synthetic_rows

    from knitcap.studies.head_fit.calibrate import decide_frames, fit_face_model

    rows = _synthetic_rows(12, 3)
    # the turned-away frames' candidates stand out like faces, each along the head's breadth
    for r in rows:
        if r["away"]:
            r.update(ridge=0.012, prominence=0.01, relief=0.8, paper_ncc=0.9, breadth_deg=85.0)
        else:
            r["breadth_deg"] = 5.0
    plain = [{k: v for k, v in r.items() if k != "breadth_deg"} for r in rows]
    gated, ungated = fit_face_model(rows), fit_face_model(plain)
    assert gated.min_confidence == ungated.min_confidence and gated.platt == ungated.platt
    assert decide_frames(gated, plain)["away_accepted"] > 0  # without the gate they pass for faces
    assert decide_frames(gated, rows)["away_accepted"] == 0
