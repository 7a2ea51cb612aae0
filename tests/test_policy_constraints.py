"""The safety constraints: each limit holds everywhere, is smooth, and leaves the rest alone."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.constraints import (
    Constraints,
    apply_orientation_limits,
    forearm_half_angle,
    limit_pull_down,
    limit_pull_up,
    soft_max,
)
from knitcap.policy.coordinates import LEFT, RIGHT
from knitcap.policy.frames import tangent_frames_local
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory

AXES = np.array([0.075, 0.10, 0.10])
D = 0.01
HEAD = Ellipsoid.from_angles([0.2, 0.1, 0.5], 0.1, 0.0, 0.4, AXES)
policies = st.integers(4, 10).flatmap(lambda n: st.lists(st.floats(0, np.pi / 2), min_size=n, max_size=n))


def elevation(p):
    return np.arcsin(np.clip(p[..., 2], -1, 1))


def test_soft_max_is_c1_and_never_below_the_floor():
    x = np.linspace(-1, 1, 20001)
    y = soft_max(x, 0.2, 0.1)
    assert y.min() >= 0.2
    np.testing.assert_allclose(y[x >= 0.3], x[x >= 0.3])
    dy = np.gradient(y, x)
    assert np.max(np.abs(np.diff(dy))) < 1e-3  # no jump in the slope


@settings(max_examples=60, deadline=None)
@given(policies)
def test_hands_stay_apart_on_random_policies(c):
    traj = DualArmTrajectory.from_policy(HEAD, Policy(c), samples=400)
    assert traj.hand_distance().min() >= 0.05 - 1e-12


@settings(max_examples=60, deadline=None)
@given(policies)
def test_every_limit_holds_along_random_policies(c):
    cons = Constraints()
    traj = DualArmTrajectory.from_policy(HEAD, Policy(c), samples=300, constraints=cons)
    for hand in (traj.left, traj.right):
        p_local = hand.p @ HEAD.head2world
        assert elevation(p_local).max() <= cons.max_pull_up + 1e-9
        assert elevation(p_local).min() >= -cons.max_pull_down - 1e-9
        assert 2 * forearm_half_angle(p_local).max() <= cons.max_forearm_angle + 1e-9
        r = hand.rotation
        np.testing.assert_allclose(
            np.einsum("nji,njk->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-10
        )
        assert np.all(np.linalg.det(r) > 0.999)


def test_pull_up_limit_keeps_the_frame_in_the_tangent_plane():
    th = np.linspace(0, np.pi / 2, 200)
    ph = np.full_like(th, 1.3)
    for side in (LEFT, RIGHT):
        o, p, n = tangent_frames_local(AXES, th, ph, D, side)
        assert elevation(p).max() > np.radians(60)  # the limit is active here
        o2, p2 = limit_pull_up(o, p, n, Constraints())
        np.testing.assert_allclose(np.sum(o2 * n, axis=1), 0, atol=1e-12)
        np.testing.assert_allclose(np.sum(p2 * n, axis=1), 0, atol=1e-12)
        assert elevation(p2).max() <= Constraints().max_pull_up + 1e-12


def test_pull_down_limit_leaves_o_unchanged():
    th = np.linspace(np.pi / 2, np.pi, 200)
    ph = np.full_like(th, 1.3)
    for side in (LEFT, RIGHT):
        o, p, n = tangent_frames_local(AXES, th, ph, D, side)
        assert elevation(p).min() < -np.radians(70)
        p2, n2 = limit_pull_down(o, p, n, Constraints(), side)
        assert elevation(p2).min() >= -Constraints().max_pull_down - 1e-12
        np.testing.assert_allclose(np.cross(o, p2), n2, atol=1e-12)  # o itself is not touched
        # the tilt is away from the head for both hands
        normal_out = side * n
        assert np.all(np.sum(p2 * normal_out, axis=1) >= -1e-12)


def test_limits_are_inactive_far_from_their_thresholds():
    th = np.linspace(0.9, 2.2, 50)
    ph = np.full_like(th, 0.3)
    o, p, n = tangent_frames_local(AXES, th, ph, D, RIGHT)
    o2, p2, n2 = apply_orientation_limits(o, p, n, Constraints(), RIGHT)
    np.testing.assert_allclose(n2, n, atol=1e-14)
    np.testing.assert_allclose(o2, o, atol=1e-14)
    np.testing.assert_allclose(p2, p, atol=1e-14)


def test_constrained_path_is_continuous():
    traj = DualArmTrajectory.from_policy(HEAD, Policy([1.4, 1.5, 0.2, 0.1, 1.5, 1.4]), samples=3000)
    for hand in (traj.left, traj.right):
        for vec in (hand.o, hand.p, hand.n):
            assert np.arccos(np.clip(np.sum(vec[1:] * vec[:-1], axis=1), -1, 1)).max() < 0.02
        assert np.linalg.norm(np.diff(hand.position, axis=0), axis=1).max() < 0.001


@pytest.mark.parametrize(
    "kwargs",
    [
        {"min_hand_distance": -0.01},
        {"max_pull_up": 2.0},
        {"max_forearm_angle": np.nan},
        {"max_pull_down": 0.05},
    ],
)
def test_bad_constraint_parameters(kwargs):
    with pytest.raises(KnitcapError):
        Constraints(**kwargs)
