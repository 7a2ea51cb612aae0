"""Finding the face by evidence (issue 14, item 1): the confidence, the refusals, --face-toward,
and the model's fitting maths against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.face import CUES, default_face_model, face_candidates, find_face
from knitcap.head.mannequin import MannequinShape, mannequin_mesh
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head
from knitcap.studies.head_fit.calibrate import choose_threshold, fit_logistic


@pytest.fixture(scope="module")
def mannequin():
    return mannequin_mesh(table=True)


@pytest.fixture(scope="module")
def smooth_mannequin():
    """A head unlike the template: a blunt, short nose (12 mm, twice as wide), a receding face."""
    shape = MannequinShape(nose_protrusion=0.012, nose_width=1.7, face_depth=-0.01, chin=0.004)
    return mannequin_mesh(table=True, shape=shape, subdivisions=5)


def _head_points(mesh, yaw, seed, sensor="kinect1"):
    f = render_scene(mesh, yaw_deg=yaw, seed=seed, sensor=sensor).frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    return pc.points[segment_head(pc.points, pc.viewpoint).head_index], pc.viewpoint, f


def _true_direction(frame):
    return frame.mesh2world[:3, :3] @ np.array([0.0, 1.0, 0.0])


@pytest.mark.parametrize(("yaw", "sensor"), [(0.0, "kinect1"), (22.0, "d435"), (-18.0, "kinect2")])
def test_faces_are_found_with_a_high_confidence(mannequin, yaw, sensor):
    pts, vp, f = _head_points(mannequin, yaw, 3, sensor)
    face = find_face(pts, vp)
    assert face.confidence > 0.8
    v = face.symmetry.v
    assert math.degrees(math.acos(np.clip(v @ _true_direction(f), -1, 1))) < 5.0
    nose_true = f.mesh2world[:3, :3] @ np.array([0.0, 0.112, -0.035]) + f.mesh2world[:3, 3]
    assert np.linalg.norm(face.symmetry.nose_tip - nose_true) < 0.01


def test_a_face_unlike_the_template_is_found_by_the_other_cues(smooth_mannequin):
    pts, vp, f = _head_points(smooth_mannequin, 12.0, 5)
    face = find_face(pts, vp)
    assert face.confidence > 0.5
    assert math.degrees(math.acos(np.clip(face.symmetry.v @ _true_direction(f), -1, 1))) < 5.0


@pytest.mark.parametrize("yaw", [100.0, 180.0, -135.0])
def test_heads_turned_away_are_refused_saying_so(mannequin, yaw):
    pts, vp, _ = _head_points(mannequin, yaw, 2)
    with pytest.raises(KnitcapError, match="turned away") as err:
        find_face(pts, vp)
    assert "\n" not in str(err.value)


def test_face_toward_searches_around_the_given_direction(mannequin):
    pts, vp, f = _head_points(mannequin, 35.0, 4)
    truth = _true_direction(f)
    face = find_face(pts, vp, face_toward=truth)
    assert math.degrees(math.acos(np.clip(face.symmetry.v @ truth, -1, 1))) < 5.0
    assert face.angle_deg < 10.0  # measured from the given direction, not the camera
    with pytest.raises(KnitcapError, match="horizontal"):
        find_face(pts, vp, face_toward=[0.0, 0.0, 1.0])


def test_candidates_carry_every_cue(mannequin):
    pts, vp, _ = _head_points(mannequin, 0.0, 1)
    cands = face_candidates(pts, vp)
    assert len(cands) >= 2
    for c in cands:
        assert set(c.cues) == set(CUES) and np.all(np.isfinite(c.vector()))


def test_the_packaged_model_was_fitted_on_the_tuning_population():
    m = default_face_model()
    assert m.meta.get("population") == "tuning" and m.meta.get("frames", 0) >= 100
    assert 0.0 < m.min_confidence < 1.0 and m.platt[0] > 0


def test_logistic_fit_satisfies_its_optimality_condition():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3))
    y = (x @ [1.5, -2.0, 0.5] + 0.3 + rng.logistic(size=300) > 0).astype(float)
    w, b = fit_logistic(x, y, l2=0.7)
    p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
    np.testing.assert_allclose(x.T @ (p - y) + 0.7 * w, 0.0, atol=1e-3)  # the gradient vanishes
    assert abs(np.sum(p - y)) < 1e-3
    # and against scipy's general optimiser on the same objective
    from scipy.optimize import minimize

    def obj(t):
        z = x @ t[:3] + t[3]
        return np.sum(np.logaddexp(0, z) - y * z) + 0.35 * t[:3] @ t[:3]

    ref = minimize(
        obj, np.zeros(4), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 20000}
    )
    np.testing.assert_allclose(np.append(w, b), ref.x, atol=1e-3)


def test_threshold_separates_when_it_can():
    assert choose_threshold(np.array([0.8, 0.9]), np.array([0.1, 0.3])) == pytest.approx(0.55)
    t = choose_threshold(np.array([0.2, 0.8, 0.9]), np.array([0.1, 0.3]))
    assert t > 0.3  # a missed refusal costs twice a refused face
