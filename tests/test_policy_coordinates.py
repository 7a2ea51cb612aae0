"""Eq. (2) and its inverse, on hand-worked cases and against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.coordinates import (
    LEFT,
    RIGHT,
    hand_position,
    partials_local,
    position_local,
    spherical_from_local,
    spherical_from_position,
)

E = Ellipsoid.from_angles([0.4, -0.2, 0.9], 0.15, 0.0, 0.6, [0.075, 0.10, 0.11])
D = 0.01


@pytest.mark.parametrize(
    "theta, phi, side, expected",
    [
        (0.0, 0.3, RIGHT, lambda e: e.center - (e.b + D) * e.v),  # back pole, any phi
        (np.pi, 1.2, LEFT, lambda e: e.center + (e.b + D) * e.v),  # front pole
        (np.pi / 2, 0.0, RIGHT, lambda e: e.center + (e.a + D) * e.u),  # right ear
        (np.pi / 2, 0.0, LEFT, lambda e: e.center - (e.a + D) * e.u),  # left ear
        (np.pi / 2, np.pi / 2, LEFT, lambda e: e.center + (e.c + D) * e.w),  # top
        (
            np.pi / 4,
            np.pi / 2,
            RIGHT,
            lambda e: e.center - (e.b + D) * np.cos(np.pi / 4) * e.v + (e.c + D) * np.sin(np.pi / 4) * e.w,
        ),
    ],
)
def test_hand_worked_positions(theta, phi, side, expected):
    np.testing.assert_allclose(hand_position(E, theta, phi, D, side), expected(E), atol=1e-12)


def test_positions_lie_on_the_offset_ellipsoid():
    rng = np.random.default_rng(3)
    th, ph = rng.uniform(0, np.pi, 50), rng.uniform(0, np.pi / 2, 50)
    q = position_local(E.semi_axes, th, ph, D, RIGHT)
    np.testing.assert_allclose(np.sum((q / (E.semi_axes + D)) ** 2, axis=1), 1.0, atol=1e-12)


def test_theta_is_the_angle_from_minus_v_on_a_sphere():
    sphere = Ellipsoid.from_angles([0, 0, 0], 0, 0, 0, [0.1, 0.1, 0.1])
    rng = np.random.default_rng(4)
    th, ph = rng.uniform(0, np.pi, 30), rng.uniform(0, np.pi / 2, 30)
    q = hand_position(sphere, th, ph, 0.0, LEFT)
    angle = np.arccos(np.clip(q @ -sphere.v / np.linalg.norm(q, axis=1), -1, 1))
    np.testing.assert_allclose(angle, th, atol=1e-9)
    # phi: angle of the uw-projection from -u (left hand)
    proj = np.stack([q @ sphere.u, q @ sphere.w], axis=1)
    np.testing.assert_allclose(np.arctan2(proj[:, 1], -proj[:, 0]), ph, atol=1e-9)


@settings(max_examples=100)
@given(st.floats(0.01, np.pi - 0.01), st.floats(0.0, np.pi / 2), st.sampled_from([LEFT, RIGHT]))
def test_inverse_round_trip(theta, phi, side):
    q = hand_position(E, theta, phi, D, side)
    th, ph, sd, rho = spherical_from_position(E, q, D)
    assert th == pytest.approx(theta, abs=1e-9)
    assert ph == pytest.approx(phi, abs=1e-7)
    assert rho == pytest.approx(1.0, abs=1e-12)
    if np.cos(phi) > 1e-9:
        assert sd == side


def test_inverse_is_undefined_at_the_poles_and_centre():
    th, ph, _, _ = spherical_from_local(E.semi_axes, [[0.0, -(E.b + D), 0.0]], D)
    assert th[0] == pytest.approx(0.0) and np.isnan(ph[0])
    with pytest.raises(KnitcapError, match="centre"):
        spherical_from_local(E.semi_axes, [[0.0, 0.0, 0.0]], D)


def test_partials_against_finite_differences():
    rng = np.random.default_rng(5)
    th, ph = rng.uniform(0, np.pi, 40), rng.uniform(0, np.pi / 2, 40)
    h = 1e-6
    for side in (LEFT, RIGHT):
        dth, dph = partials_local(E.semi_axes, th, ph, D, side)
        fd_th = (
            position_local(E.semi_axes, th + h, ph, D, side)
            - position_local(E.semi_axes, th - h, ph, D, side)
        ) / (2 * h)
        fd_ph = (
            position_local(E.semi_axes, th, ph + h, D, side)
            - position_local(E.semi_axes, th, ph - h, D, side)
        ) / (2 * h)
        np.testing.assert_allclose(dth, fd_th, atol=1e-8)
        np.testing.assert_allclose(dph, fd_ph, atol=1e-8)


def test_bad_side_and_delta():
    with pytest.raises(KnitcapError, match="side"):
        position_local(E.semi_axes, 0.1, 0.1, D, 0)
    with pytest.raises(KnitcapError, match="Delta"):
        position_local(E.semi_axes, 0.1, 0.1, -0.2, RIGHT)
