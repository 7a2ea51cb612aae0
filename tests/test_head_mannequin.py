"""The procedural mannequin: a closed surface whose upper head is exactly its ground-truth ellipsoid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from knitcap.errors import KnitcapError
from knitcap.head.mannequin import NOSE_TIP, SEMI_AXES, mannequin_head_model, mannequin_mesh, mannequin_parts


@pytest.fixture(scope="module")
def parts():
    return mannequin_parts(table=True)


def test_every_part_is_watertight_and_encloses_volume(parts):
    assert set(parts) == {"head", "base", "table"}
    for mesh in parts.values():
        assert mesh.is_watertight
        assert mesh.is_winding_consistent
        assert mesh.volume > 0
    assert mannequin_mesh(table=True).is_watertight


def test_upper_skull_away_from_face_and_ears_lies_on_the_ellipsoid(parts):
    v = np.asarray(parts["head"].vertices)
    d = v / np.linalg.norm(v, axis=1, keepdims=True)
    # above the uv-plane, outside the face (front) and the ears (sides)
    sel = (v[:, 2] > 0.005) & (d[:, 1] < 0.3) & (np.abs(d[:, 0]) < 0.5)
    assert sel.sum() > 3000
    a, b, c = SEMI_AXES
    implicit = (v[sel, 0] / a) ** 2 + (v[sel, 1] / b) ** 2 + (v[sel, 2] / c) ** 2 - 1
    assert np.max(np.abs(implicit)) < 1e-9


def test_nose_tip_is_the_frontmost_point_of_the_head(parts):
    v = np.asarray(parts["head"].vertices)
    front = v[np.argmax(v[:, 1])]
    assert np.linalg.norm(front - np.asarray(NOSE_TIP)) < 0.002


def test_head_is_mirror_symmetric_about_x0(parts):
    v = np.asarray(parts["head"].vertices)
    dist, _ = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    assert dist.max() < 1e-9


def test_scale_scales_everything_about_the_origin():
    m1 = mannequin_mesh(1.0, subdivisions=4)
    m2 = mannequin_mesh(1.3, subdivisions=4)
    assert np.allclose(m2.bounds, 1.3 * m1.bounds)
    head = mannequin_head_model(1.3)
    assert np.allclose(head.ellipsoid.semi_axes, 1.3 * np.asarray(SEMI_AXES))
    assert np.allclose(head.nose_tip, 1.3 * np.asarray(NOSE_TIP))
    assert np.allclose(head.ellipsoid.head2world, np.eye(3))


def test_options_remove_parts():
    with_ears = mannequin_parts(subdivisions=4)["head"]
    without = mannequin_parts(ears=False, neck=False, base=False, subdivisions=4)
    assert set(without) == {"head"}
    assert np.abs(without["head"].vertices[:, 0]).max() < np.abs(with_ears.vertices[:, 0]).max() - 0.01
    assert without["head"].vertices[:, 2].min() > -0.2  # no neck


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_bad_scale_is_a_knitcap_error(scale):
    with pytest.raises(KnitcapError):
        mannequin_mesh(scale)
    with pytest.raises(KnitcapError):
        mannequin_head_model(scale)
