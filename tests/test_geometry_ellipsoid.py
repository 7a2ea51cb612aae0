"""Ellipsoid construction, frames and the paper's angle convention, against explicit matrices."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid, angles_from_rotation, rotation_from_angles

angle = st.floats(-np.pi, np.pi, allow_nan=False)


def rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@given(angle, st.floats(-1.4, 1.4), angle)
def test_angles_are_intrinsic_rotations_applied_in_reverse_order(alpha, beta, gamma):
    # Intrinsic: first gamma about w (= z), then beta about the new v, then alpha about the newest u.
    r = np.eye(3)
    for axis_index, ang in ((2, gamma), (1, beta), (0, alpha)):
        axis = r[:, axis_index]
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        step = np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k  # Rodrigues about the current axis
        r = step @ r
    np.testing.assert_allclose(rotation_from_angles(alpha, beta, gamma), r, atol=1e-12)
    np.testing.assert_allclose(
        rotation_from_angles(alpha, beta, gamma), rz(gamma) @ ry(beta) @ rx(alpha), atol=1e-12
    )
    back = angles_from_rotation(rz(gamma) @ ry(beta) @ rx(alpha))
    np.testing.assert_allclose(rotation_from_angles(*back), rz(gamma) @ ry(beta) @ rx(alpha), atol=1e-12)


def test_gamma_turns_the_face_direction_about_the_vertical():
    e = Ellipsoid.from_angles([0, 0, 0], 0, 0, np.pi / 2, [0.075, 0.1, 0.1])
    np.testing.assert_allclose(e.v, [-1, 0, 0], atol=1e-12)  # v = +y turned by 90 deg about z
    np.testing.assert_allclose(e.w, [0, 0, 1], atol=1e-12)


@settings(max_examples=50)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), angle, angle, angle)
def test_local_world_round_trip_and_implicit(center, alpha, beta, gamma):
    e = Ellipsoid.from_angles(center, alpha, beta, gamma, [0.07, 0.1, 0.12])
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(20, 3))
    np.testing.assert_allclose(e.to_world(e.to_local(pts)), pts, atol=1e-12)
    on = e.surface_points(rng.uniform(0, np.pi, 20), rng.uniform(0, 2 * np.pi, 20))
    np.testing.assert_allclose(e.implicit(on), 0, atol=1e-12)


def test_normal_matches_gradient_by_finite_differences():
    e = Ellipsoid.from_angles([0.1, -0.2, 0.3], 0.2, -0.1, 0.7, [0.07, 0.1, 0.12])
    rng = np.random.default_rng(1)
    pts = e.surface_points(rng.uniform(0.1, 3.0, 30), rng.uniform(0, 6.28, 30))
    h = 1e-6
    grad = np.stack(
        [(e.implicit(pts + h * d) - e.implicit(pts - h * d)) / (2 * h) for d in np.eye(3)], axis=-1
    )
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    np.testing.assert_allclose(e.normal(pts), grad, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"semi_axes": [0.1, 0.0, 0.1]}, "semi-axes must be > 0"),
        ({"semi_axes": [0.1, -1, 0.1]}, "semi-axes must be > 0"),
        ({"semi_axes": [0.1, np.nan, 0.1]}, "finite"),
        ({"center": [0, 0]}, "center must have 3"),
        ({"head2world": np.diag([1.0, 1.0, -1.0])}, "right-handed"),
        ({"head2world": np.ones((3, 3))}, "orthonormal"),
    ],
)
def test_bad_ellipsoids_are_refused(kwargs, message):
    args = {"center": [0, 0, 0], "head2world": np.eye(3), "semi_axes": [0.075, 0.1, 0.1]} | kwargs
    with pytest.raises(KnitcapError, match=message):
        Ellipsoid(
            np.asarray(args["center"], float),
            np.asarray(args["head2world"], float),
            np.asarray(args["semi_axes"], float),
        )


def test_dict_round_trip():
    e = Ellipsoid.from_angles([0.1, 0.2, 0.3], 0.1, 0.0, -0.4, [0.075, 0.1, 0.1])
    f = Ellipsoid.from_dict(e.to_dict())
    np.testing.assert_allclose(f.head2world, e.head2world, atol=1e-15)
    np.testing.assert_allclose(f.center, e.center)
    assert f.angles == pytest.approx(e.angles)
