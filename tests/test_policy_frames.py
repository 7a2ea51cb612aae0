"""Hand frames of eqs. (3), (4): tangency (finite differences of Q), orthonormality, handedness,
equal and opposite orthogonalisation, mirror symmetry, continuity."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.policy.coordinates import LEFT, RIGHT, position_local
from knitcap.policy.frames import raw_vectors_local, tangent_frames_local

AXES = np.array([0.075, 0.10, 0.11])
D = 0.01
MIRROR = np.diag([-1.0, 1.0, 1.0])  # reflection in the vw-plane


def fd_vectors(theta, phi, side, h=1e-6):
    dq_dth = (
        position_local(AXES, theta + h, phi, D, side) - position_local(AXES, theta - h, phi, D, side)
    ) / (2 * h)
    dq_dph = (
        position_local(AXES, theta, phi + h, D, side) - position_local(AXES, theta, phi - h, D, side)
    ) / (2 * h)
    return dq_dth, dq_dph


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


grid = st.tuples(st.floats(0.05, np.pi - 0.05), st.floats(0.0, np.pi / 2), st.sampled_from([LEFT, RIGHT]))


@settings(max_examples=100)
@given(grid)
def test_raw_vectors_are_the_normalised_gradients(args):
    theta, phi, side = args
    o, p = raw_vectors_local(AXES, theta, phi, D, side)
    dq_dth, dq_dph = fd_vectors(theta, phi, side)
    np.testing.assert_allclose(p, unit(dq_dth), atol=1e-7)
    np.testing.assert_allclose(o, -unit(dq_dph), atol=1e-7)


@settings(max_examples=100)
@given(grid)
def test_frames_are_orthonormal_right_handed_and_tangent(args):
    theta, phi, side = args
    o, p, n = tangent_frames_local(AXES, theta, phi, D, side)
    r = np.stack([o, p, n], axis=-1)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) > 0.999999
    q = position_local(AXES, theta, phi, D, side)
    normal = unit(q / (AXES + D) ** 2)  # gradient of the offset ellipsoid's implicit function
    assert abs(o @ normal) < 1e-12 and abs(p @ normal) < 1e-12
    assert abs(abs(n @ normal) - 1) < 1e-12
    # right hand's n points away from the head, the left hand's towards it
    assert np.sign(n @ normal) == side


@settings(max_examples=100)
@given(grid)
def test_orthogonalisation_turns_o_and_p_by_equal_and_opposite_angles(args):
    theta, phi, side = args
    o, p = raw_vectors_local(AXES, theta, phi, D, side)
    o2, p2, n = tangent_frames_local(AXES, theta, phi, D, side)
    turn_o = np.arctan2(np.cross(o, o2) @ n, o @ o2)
    turn_p = np.arctan2(np.cross(p, p2) @ n, p @ p2)
    assert abs(turn_o + turn_p) < 1e-10
    angle = np.arccos(np.clip(o @ p, -1, 1))
    assert abs(abs(turn_o) - abs(np.pi / 2 - angle) / 2) < 1e-10


def test_mirror_symmetry_of_the_two_hands():
    rng = np.random.default_rng(8)
    th, ph = rng.uniform(0, np.pi, 60), rng.uniform(0, np.pi / 2, 60)
    ql, qr = position_local(AXES, th, ph, D, LEFT), position_local(AXES, th, ph, D, RIGHT)
    np.testing.assert_allclose(ql, qr @ MIRROR, atol=1e-15)
    ol, pl, nl = tangent_frames_local(AXES, th, ph, D, LEFT)
    orr, pr, nr = tangent_frames_local(AXES, th, ph, D, RIGHT)
    np.testing.assert_allclose(ol, orr @ MIRROR, atol=1e-12)
    np.testing.assert_allclose(pl, pr @ MIRROR, atol=1e-12)
    np.testing.assert_allclose(nl, -(nr @ MIRROR), atol=1e-12)


def test_frames_are_defined_and_continuous_through_the_poles():
    th = np.linspace(0, np.pi, 2001)
    ph = 0.6 + 0.4 * np.sin(2 * th)
    for side in (LEFT, RIGHT):
        o, p, n = tangent_frames_local(AXES, th, ph, D, side)
        assert np.all(np.isfinite(o)) and np.all(np.isfinite(p))
        for vec in (o, p, n):
            step = np.arccos(np.clip(np.sum(vec[1:] * vec[:-1], axis=1), -1, 1))
            assert step.max() < 0.01  # no jump: 2000 steps over the path
