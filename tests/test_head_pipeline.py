"""The whole pipeline (paper §III) on rendered frames, measured against the rendered mesh's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS
from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh
from knitcap.head.pipeline import fit_head
from knitcap.head.scene import render_scene


@pytest.fixture(scope="module")
def mannequin():
    return mannequin_mesh(table=True)


def _fit(scene, **kw):
    f = scene.frame
    return fit_head(cloud_from_points(f.points, viewpoint=f.viewpoint), **kw)


def test_mannequin_fit_matches_the_ground_truth(mannequin):
    scene = render_scene(mannequin, head_position=(0.06, -0.04, 0.0), yaw_deg=15.0,
                         head_truth=mannequin_head_model(), seed=4)  # fmt: skip
    truth = scene.head_truth
    head = _fit(scene, seed=2)
    e = head.ellipsoid
    alpha, beta, gamma = e.angles
    # this placement's heading is 2.9-3.5 degrees off whatever the CMA-ES seed, with or without the
    # outline (the face finder's error: the refinement's gamma' moves it by 0.6 at most); the target
    # of issue 14 is 5 degrees
    assert math.degrees(gamma) == pytest.approx(15.0, abs=4.0)
    assert abs(math.degrees(beta)) < 0.5  # beta = 0 initially (§III-A); gamma' about a tilted w adds a little
    assert abs(math.degrees(alpha)) < 10.0
    assert np.linalg.norm(head.nose_tip - truth.nose_tip) < 0.008
    plane_angle = math.degrees(math.acos(abs(head.symmetry_plane[1] @ truth.symmetry_plane[1])))
    assert plane_angle < 4.0  # the same angle
    assert e.a == pytest.approx(0.075, abs=0.005)
    assert e.b == e.c
    assert e.b == pytest.approx(0.10, abs=0.015)
    assert np.linalg.norm(e.center - truth.ellipsoid.center) < 0.02
    # the fitted ellipsoid against the ground-truth surface: vertices of the upper skull
    v = np.asarray(mannequin.vertices)
    upper = v[(v[:, 2] > 0.0) & (np.linalg.norm(v, axis=1) < 0.2)]
    world = upper @ scene.frame.mesh2world[:3, :3].T + scene.frame.mesh2world[:3, 3]
    assert np.sqrt(np.mean(e.signed_distance(world) ** 2)) < 0.006
    hist = head.extra["rmsd_history"]
    run = head.extra["fit"]["generations_run"]
    assert GENERATIONS <= run <= MAX_GENERATIONS and len(hist) == run + 1 and hist[-1] < hist[0]
    assert head.extra["fit"]["converged"] is True or run == MAX_GENERATIONS
    assert head.extra["rmsd_upper_head"] < 0.004


@pytest.fixture(scope="module")
def scan(head_scan_path):
    from knitcap.studies.head_fit import scan_subject

    return scan_subject(head_scan_path)


def test_scan_fit_finds_the_nose_and_the_symmetry_plane(scan):
    from knitcap.studies.head_fit import run_trial

    trial, _, _ = run_trial(scan, 0, -12.0, (0.05, 0.03), seed=7, generations=30)
    assert trial.nose_error_mm < 10.0
    assert trial.plane_angle_deg < 3.0
    assert abs(trial.gamma_error_deg) < 3.0
    assert trial.rmsd_mesh_mm < 10.0
    assert trial.rmsd_visible_mm < 5.0


@pytest.mark.parametrize("yaw", [90.0, 180.0])
def test_head_turned_away_is_refused(mannequin, yaw):
    scene = render_scene(mannequin, yaw_deg=yaw, seed=1)
    with pytest.raises(KnitcapError, match="turned away") as err:
        _fit(scene)
    assert "\n" not in str(err.value)


def test_scan_turned_away_is_refused(scan):
    scene = render_scene(scan.mesh, yaw_deg=90.0, seed=2)
    with pytest.raises(KnitcapError, match="turned away"):
        _fit(scene)


def test_no_head_in_the_region_of_interest(mannequin):
    scene = render_scene(mannequin, seed=1)
    with pytest.raises(KnitcapError, match="no head in the region of interest"):
        _fit(scene, roi=(2.0, 3.0, 2.0, 3.0, 2.0, 3.0))


def test_the_fit_is_reproducible_from_its_seed(mannequin):
    scene = render_scene(mannequin, seed=5)
    a = _fit(scene, seed=9, generations=5, max_generations=None)
    b = _fit(scene, seed=9, generations=5, max_generations=None)
    assert np.array_equal(a.ellipsoid.center, b.ellipsoid.center)
    assert a.extra["rmsd_history"] == b.extra["rmsd_history"]


def test_without_a_viewpoint_the_search_covers_every_direction(mannequin):
    scene = render_scene(mannequin, head_position=(0.0, 0.05, 0.0), yaw_deg=-12.0, seed=8)
    f = scene.frame
    head = fit_head(cloud_from_points(f.points))  # no viewpoint: the origin, and unknown
    assert math.degrees(head.ellipsoid.angles[2]) == pytest.approx(-12.0, abs=3.0)
    truth_nose = f.mesh2world[:3, :3] @ np.array([0.0, 0.112, -0.035]) + f.mesh2world[:3, 3]
    assert np.linalg.norm(head.nose_tip - truth_nose) < 0.01


def test_the_objective_drops_the_tof_cameras_flying_pixels_and_weighs_the_rest(mannequin):
    """On a time-of-flight frame the default fit leaves out the flying pixels of the head's rim and
    weighs its points by their footprints (knitcap.head.footprint); ``footprint=False`` is the
    paper's plain mean over every upper-head point."""
    scene = render_scene(mannequin, head_position=(0.03, 0.02, 0.0), yaw_deg=8.0, seed=6, sensor="kinect2")
    weighed = _fit(scene, seed=3, generations=5, max_generations=None)
    plain = _fit(scene, seed=3, generations=5, max_generations=None, footprint=False)
    fw, fp = weighed.extra["fit"], plain.extra["fit"]
    assert fw["footprint_weights"] and fw["max_incidence_deg"] == 75.0
    assert fw["n_flying_pixels"] > 0
    assert not fp["footprint_weights"] and fp["n_flying_pixels"] == 0
    assert not np.array_equal(weighed.ellipsoid.center, plain.ellipsoid.center)


@pytest.mark.parametrize(
    "kw",
    [
        {"max_incidence_deg": 90.0},
        {"max_incidence_deg": float("nan")},
        {"flying_jump": 0.0},
        {"flying_jump": -1.0},
    ],
)
def test_impossible_footprint_parameters_are_refused(mannequin, kw):
    scene = render_scene(mannequin, seed=5)
    with pytest.raises(KnitcapError, match=r"incidence|flying"):
        _fit(scene, generations=1, max_generations=None, **kw)
