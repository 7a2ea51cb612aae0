"""The sensor models (issue 14, item 4) against their published formulas on analytic scenes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from knitcap.errors import KnitcapError
from knitcap.head.sensors import (
    D435,
    D435_SUBPIXEL,
    EDGE_JUMP,
    KINECT_V2,
    get_sensor,
    multipath_bias,
    render_depth,
    stereo_rms,
    tof_axial_sigma,
)


def _small(intr):
    """The same sensor with a 160 x 120 crop around the principal point (faster to render)."""
    return replace(intr, width=160, height=120, cx=79.5, cy=59.5)


def _wall(distance: float, size: float = 6.0):
    box = trimesh.creation.box(extents=(size, size, 0.01))
    box.apply_translation([0.0, 0.0, distance + 0.005])
    return box


def test_tof_axial_noise_on_a_frontal_wall_matches_fankhauser():
    frame = render_depth(_wall(1.5), np.eye(4), sensor="kinect2", intrinsics=_small(KINECT_V2), rng=4)
    assert frame.depth.shape == (120, 160)
    centre = frame.depth[10:110, 10:150]  # frontal (theta < 6 degrees), away from the image edges
    expected = 0.001 * (1.5 - 0.5 * 1.5 + 0.3 * 1.5**2)
    assert np.nanstd(centre) == pytest.approx(expected, rel=0.05)
    assert tof_axial_sigma(1.0, 0.0) == pytest.approx(0.0013)


def test_stereo_noise_grows_with_z_squared():
    for z in (0.6, 1.2):
        frame = render_depth(_wall(z), np.eye(4), sensor="d435", intrinsics=_small(D435), rng=5)
        centre = frame.depth[10:110, 10:150]
        expected = z**2 * D435_SUBPIXEL / (D435.fx * D435.baseline)
        assert np.nanstd(centre) == pytest.approx(expected, rel=0.1)
        assert float(stereo_rms(z)) == pytest.approx(expected)


def _box_before_wall():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    box.apply_translation([0.0, 0.0, 0.8])
    return trimesh.util.concatenate([box, _wall(1.6)])


def test_flying_pixels_only_at_depth_edges_for_time_of_flight():
    scene = _box_before_wall()
    clean = render_depth(scene, np.eye(4), sensor="kinect2", noise=False)
    noisy = render_depth(scene, np.eye(4), sensor="kinect2", rng=1)
    z0 = clean.depth
    # between the box's front (0.7 m) and the wall (1.6 m): only flying pixels land there
    between = (noisy.depth > 0.75) & (noisy.depth < 1.55)
    assert between.sum() > 20
    pad = np.pad(z0, 1, constant_values=np.nan)
    win = np.lib.stride_tricks.sliding_window_view(pad, (3, 3))
    jump = np.nanmax(win, axis=(-1, -2)) - np.nanmin(win, axis=(-1, -2))
    assert np.all(jump[between] > EDGE_JUMP)
    k1 = render_depth(scene, np.eye(4), sensor="kinect1", rng=1)
    assert ((k1.depth > 0.75) & (k1.depth < 1.55)).sum() < 0.2 * between.sum()


def test_multipath_lengthens_concave_corners_only():
    z = np.full((60, 60), 1.0)
    z[:, 30:] = 1.0 + 0.004 * np.arange(30)  # a convex crease at column 30 ...
    z[:, :30] = 1.0 + 0.004 * np.arange(30)[::-1]  # ... made concave: a valley seen from the camera
    bias = multipath_bias(z)
    assert bias[30, 30] == 0.0 or bias[30, 30] < bias[30, 5]  # the valley floor is in front: no bias
    assert np.all(bias >= 0) and np.all(bias <= 0.01)
    flat = multipath_bias(np.full((40, 40), 1.2))
    assert np.allclose(flat[10:30, 10:30], 0.0)


def test_stereo_occlusion_band_left_of_a_foreground_object():
    scene = _box_before_wall()
    clean_truth = render_depth(scene, np.eye(4), sensor="d435", noise=False)
    noisy = render_depth(scene, np.eye(4), sensor="d435", rng=2)
    row = 240
    # The box spans x in [-0.1, 0.1], z in [0.7, 0.9]; the wall is at z = 1.6. The reference imager
    # (the origin) sees the wall left of the box for x < -0.1 * 1.6 / 0.7; the second imager at
    # (B, 0, 0) sees past the box's front left corner only for x < B - (0.1 + B) * 1.6 / 0.7. Between
    # the two lies the band that stereo cannot match.
    b = D435.baseline
    seen_ref = -0.1 * 1.6 / 0.7
    seen_second = b - (0.1 + b) * 1.6 / 0.7
    u = np.arange(D435.width)
    x_wall = (u - D435.cx) * 1.6 / D435.fx
    band = (x_wall > seen_second + 0.004) & (x_wall < seen_ref - 0.004)
    wall_px = np.abs(clean_truth.depth[row] - 1.6) < 1e-6
    assert band.sum() > 10 and np.all(wall_px[band])
    assert np.all(np.isnan(noisy.depth[row][band]))
    far = ((x_wall < seen_second - 0.02) | (x_wall > -seen_ref + 0.02)) & (np.abs(x_wall) < 0.8) & wall_px
    assert np.mean(np.isfinite(noisy.depth[row][far])) > 0.95


def test_unknown_sensor():
    with pytest.raises(KnitcapError, match="kinect1, kinect2, d435"):
        get_sensor("kinect3")
    assert math.isclose(get_sensor("d435").max_incidence_deg, 75.0)
