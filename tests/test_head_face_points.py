"""The points the face search runs on: the head's without the far ends of veils (knitcap.head.footprint
module docstring, issue 14). Measured on a Kinect v2 frame where the veils had the face refused."""

from __future__ import annotations

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.face import default_face_model, face_candidates, find_face
from knitcap.head.footprint import VEIL_DEG, veil_mask
from knitcap.head.mannequin import mannequin_mesh
from knitcap.head.pipeline import face_search_points, fit_head
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head
from knitcap.studies.head_fit.subjects import heading_error_deg


@pytest.fixture(scope="module")
def tof_frame():
    scene = render_scene(mannequin_mesh(table=True), head_position=(0.02, 0.03, 0.0), yaw_deg=10.0, seed=2,
                         sensor="kinect2")  # fmt: skip
    f = scene.frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    return pc, segment_head(pc.points, pc.viewpoint)


def test_the_face_points_are_the_head_without_its_veils(tof_frame):
    pc, seg = tof_frame
    pts, n = face_search_points(pc, seg.head_index, pc.viewpoint)
    veil = veil_mask(pc.points, pc.pixels, pc.image_shape, pc.viewpoint, VEIL_DEG, subset=seg.head_index)
    assert n == veil.sum() > 0 and n < 0.1 * len(seg.head_index)
    assert np.array_equal(pts, pc.points[seg.head_index][~veil])


def test_without_an_image_or_a_camera_every_head_point_is_searched(tof_frame):
    pc, seg = tof_frame
    head = pc.points[seg.head_index]
    for vp, deg in ((None, VEIL_DEG), (pc.viewpoint, None)):
        pts, n = face_search_points(pc, seg.head_index, vp, deg)
        assert n == 0 and np.array_equal(pts, head)
    loose = cloud_from_points(pc.points, viewpoint=pc.viewpoint)  # (n, 3): no pixels
    pts, n = face_search_points(loose, seg.head_index, loose.viewpoint)
    assert loose.pixels is None and n == 0 and np.array_equal(pts, head)
    # a veil angle that takes most of the head leaves the search all of it
    pts, n = face_search_points(pc, seg.head_index, pc.viewpoint, 89.9)
    assert n == 0 and len(pts) == len(head)


def test_fit_head_reports_the_veils_and_refuses_an_impossible_angle(tof_frame):
    pc, _ = tof_frame
    head = fit_head(pc, generations=2, max_generations=None, seed=1)
    assert head.extra["fit"]["n_veil_points"] > 0
    assert (
        fit_head(pc, generations=2, max_generations=None, seed=1, veil_deg=None).extra["fit"]["n_veil_points"]
        == 0
    )
    for bad in (0.0, 90.0, float("nan"), -3.0):
        with pytest.raises(KnitcapError, match="veil angle"):
            fit_head(pc, generations=1, max_generations=None, veil_deg=bad)


def test_a_scanned_face_on_a_time_of_flight_camera_is_found_without_its_veils(head_scan_path):
    """Scan deformation rs10 of the reported population, Kinect v2, placement 2: with every head
    point the right candidate's template match is 0.31 (the face was refused); without the veils
    (177 of 5,849 head points) it is 0.90 and the face is found, the nose 2 mm off."""
    from knitcap.studies.head_fit import trials
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.study import PopulationSettings, specs_of
    from knitcap.studies.head_fit.subjects import build_subject

    s = PopulationSettings(population="report", seed=0, scan_path=str(head_scan_path))
    specs = specs_of(s)
    i = next(k for k, sp in enumerate(specs) if sp.name == "rs10")
    subj = build_subject(specs[i], s.scan_path, seed=i)
    pl = next(p for p in placements(i, s.placements, s.away, s.seed, s.population) if p.index == 2)
    f, clouds = trials.render(subj, pl, "kinect2", 1)
    _, nose_true, v_true = trials._truth_in_world(subj, f.mesh2world)
    pc = cloud_from_points(clouds[0], viewpoint=f.viewpoint)
    seg = segment_head(pc.points, pc.viewpoint)

    def right_ncc(points: np.ndarray) -> float:
        cands = face_candidates(points, pc.viewpoint)
        right = [
            c.cues["ncc"]
            for c in cands
            if np.linalg.norm(c.nose_tip - nose_true) <= 0.015 and heading_error_deg(c.axis.d, v_true) <= 10
        ]
        assert right, "no right candidate"
        return max(right)

    pts, n = face_search_points(pc, seg.head_index, pc.viewpoint)
    assert 0 < n < 0.05 * len(seg.head_index)
    assert right_ncc(pc.points[seg.head_index]) < 0.6
    assert right_ncc(pts) > 0.8
    face = find_face(pts, pc.viewpoint)
    assert face.confidence >= default_face_model().min_confidence
    assert np.linalg.norm(face.symmetry.nose_tip - nose_true) < 0.010
