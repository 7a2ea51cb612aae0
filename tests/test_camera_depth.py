"""The virtual Kinect: geometry against analytic scenes, noise against the published model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from knitcap.head.camera import default_camera_pose, look_at
from knitcap.head.sensors import KINECT_V1, axial_sigma, lateral_sigma_px, quantize_depth, render_depth


def _wall(distance: float):
    """A 4 x 4 m wall facing the camera at the origin looking along +z (optical frame = world)."""
    box = trimesh.creation.box(extents=(4.0, 4.0, 0.01))
    box.apply_translation([0.0, 0.0, distance + 0.005])
    return box


def test_noise_free_wall_has_the_exact_depth_everywhere():
    frame = render_depth(_wall(1.2), np.eye(4), noise=False, quantize=False)
    assert frame.valid.all()
    assert np.allclose(frame.depth, 1.2, atol=1e-9)
    # back-projection through the pixel centres: x = (u - cx) z / fx
    u = np.arange(KINECT_V1.width)
    assert np.allclose(frame.points[0, :, 0], (u - 319.5) * 1.2 / 525.0)
    assert np.allclose(frame.points[:, :, 2], 1.2)


def test_noise_free_sphere_points_lie_on_the_sphere_and_fill_its_silhouette():
    r, d = 0.1, 1.0
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    sphere.apply_translation([0.0, 0.0, d])
    frame = render_depth(sphere, np.eye(4), noise=False, quantize=False, max_incidence_deg=89.9)
    p = frame.valid_points()
    radial = np.linalg.norm(p - [0.0, 0.0, d], axis=1)
    assert np.all(np.abs(radial - r) < 3e-4)  # the icosphere's facets are within 0.1 mm
    # silhouette: the cone tangent to the sphere, an ellipse of semi-axes f tan(asin(r/d)) in the image
    rad_px = 525.0 * math.tan(math.asin(r / d))
    assert frame.valid.sum() == pytest.approx(math.pi * rad_px**2, rel=0.02)


def test_axial_noise_on_a_frontal_wall_matches_nguyen_izadi_lovell():
    frame = render_depth(_wall(1.0), np.eye(4), noise=True, quantize=False, rng=3)
    expected = 0.0012 + 0.0019 * (1.0 - 0.4) ** 2  # theta = 0
    assert np.nanstd(frame.depth) == pytest.approx(expected, rel=0.03)
    assert np.nanmean(frame.depth) == pytest.approx(1.0, abs=2e-5)


def test_noise_model_formulas():
    assert axial_sigma(0.4, 0.0) == pytest.approx(0.0012)
    assert axial_sigma(2.4, 0.0) == pytest.approx(0.0012 + 0.0019 * 4.0)
    steep = 0.0001 / math.sqrt(1.0) * (math.pi / 3) ** 2 / (math.pi / 6) ** 2
    assert axial_sigma(1.0, math.pi / 3) == pytest.approx(0.0012 + 0.0019 * 0.36 + steep)
    assert lateral_sigma_px(0.0) == pytest.approx(0.8)
    assert lateral_sigma_px(math.pi / 4) == pytest.approx(0.835)


def test_quantised_depth_has_eighth_pixel_disparities():
    z = np.linspace(0.5, 3.0, 1000)
    q = quantize_depth(z)
    disparity = 525.0 * 0.075 / q
    assert np.allclose(disparity * 8, np.round(disparity * 8), atol=1e-6)
    # the error is at most half a step: dz = z^2 / (f b) * step / 2
    assert np.all(np.abs(q - z) <= z**2 / (525.0 * 0.075) / 16 * 1.0001 + 1e-12)


def test_look_at_and_default_pose():
    pose = look_at([1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    rot = pose[:3, :3]
    assert np.allclose(rot.T @ rot, np.eye(3))
    assert np.linalg.det(rot) == pytest.approx(1.0)
    assert np.allclose(rot[:, 2], -np.array([1.0, 2.0, 3.0]) / math.sqrt(14))
    assert rot[2, 1] < 0  # image down (+y) points downwards in the world
    cam = default_camera_pose([0.1, 0.2, 0.3])
    eye = cam[:3, 3]
    assert np.linalg.norm(eye - [0.1, 0.2, 0.3]) == pytest.approx(0.9)
    assert math.degrees(math.asin(-cam[2, 2])) == pytest.approx(45.0)
