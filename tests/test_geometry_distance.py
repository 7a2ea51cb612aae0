"""Eberly's point-to-ellipsoid distance against brute-force sampling and scipy.optimize."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from knitcap.errors import KnitcapError
from knitcap.geometry.distance import batch_ellipsoid_signed_distance, ellipsoid_signed_distance
from knitcap.geometry.ellipsoid import Ellipsoid


def dense_surface(e: np.ndarray, n: int = 500) -> np.ndarray:
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(-np.pi, np.pi, 2 * n))
    return np.stack(
        [e[0] * np.sin(th) * np.cos(ph), e[1] * np.sin(th) * np.sin(ph), e[2] * np.cos(th)], -1
    ).reshape(-1, 3)


def optimised_distance(e: np.ndarray, y: np.ndarray) -> float:
    """Minimise |x(theta, phi) - y| over the surface from many starts (an independent solver)."""

    def f(ang: np.ndarray) -> float:
        th, ph = ang
        x = np.array([e[0] * np.sin(th) * np.cos(ph), e[1] * np.sin(th) * np.sin(ph), e[2] * np.cos(th)])
        return float(np.sum((x - y) ** 2))

    best = np.inf
    for th0 in np.linspace(0.2, np.pi - 0.2, 5):
        for ph0 in np.linspace(-np.pi, np.pi, 8, endpoint=False):
            r = minimize(
                f, [th0, ph0], method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-18, "maxiter": 4000}
            )
            best = min(best, r.fun)
    return float(np.sqrt(best))


AXES = [
    np.array([0.075, 0.10, 0.10]),
    np.array([0.12, 0.07, 0.09]),
    np.array([0.1, 0.1, 0.1]),
    np.array([0.05, 0.08, 0.2]),
]


@pytest.mark.parametrize("e", AXES, ids=lambda e: "x".join(f"{v:g}" for v in e))
def test_against_brute_force_including_degenerate_points(e):
    rng = np.random.default_rng(42)
    pts = rng.normal(size=(400, 3)) * e * 1.2
    pts[:40, 0] = 0  # on coordinate planes and axes: Eberly's degenerate cases
    pts[40:80, 1] = 0
    pts[80:120, 2] = 0
    pts[120:140, 1:] = 0
    pts[140:160, ::2] = 0
    pts[160:170] = 0  # the centre
    pts[170:200] *= 0.2  # deep inside
    dist, closest = ellipsoid_signed_distance(pts, e)
    surf = dense_surface(e)
    brute, _ = cKDTree(surf).query(pts)
    spacing = np.pi * e.max() / 500
    assert np.max(np.abs(np.abs(dist) - brute)) < spacing  # brute force is an upper bound within its grid
    assert np.all(np.abs(dist) <= brute + 1e-12)
    np.testing.assert_allclose(np.sum((closest / e) ** 2, axis=1), 1.0, atol=1e-12)
    inside = np.sum((pts / e) ** 2, axis=1) < 1
    assert np.all((dist < 0) == inside)
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), np.abs(dist), atol=1e-15)


def test_against_scipy_optimize():
    e = np.array([0.075, 0.1, 0.11])
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(12, 3)) * 0.1
    pts[0] = [0.0, 0.0, 0.01]  # near the centre, on the small-axis plane
    pts[1] = [0.0, 0.05, 0.0]
    dist, _ = ellipsoid_signed_distance(pts, e)
    for y, d in zip(pts, dist, strict=True):
        assert abs(d) == pytest.approx(optimised_distance(e, y), abs=1e-8)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.02, 0.3), min_size=3, max_size=3),
    st.lists(st.floats(-0.5, 0.5, allow_subnormal=False), min_size=3, max_size=3),
)
def test_closest_point_is_a_stationary_point(axes, point):
    e = np.array(axes)
    y = np.array(point)
    dist, x = ellipsoid_signed_distance(y[None], e)
    x = x[0]
    assert np.sum((x / e) ** 2) == pytest.approx(1.0, abs=1e-10)
    if abs(dist[0]) > 1e-9:
        # y - x is parallel to the surface normal at x (first-order optimality)
        normal = x / e**2
        normal /= np.linalg.norm(normal)
        diff = (y - x) / np.linalg.norm(y - x)
        assert abs(abs(np.dot(diff, normal)) - 1.0) < 1e-7
    # no sampled surface point is closer
    surf = dense_surface(e, 60)
    assert abs(dist[0]) <= np.min(np.linalg.norm(surf - y, axis=1)) + 1e-12


def test_world_frame_distance_and_shapes():
    e = Ellipsoid.from_angles([0.3, -0.1, 0.5], 0.1, 0.0, 0.8, [0.075, 0.1, 0.1])
    pts = e.to_world(np.array([[0.0, 0.0, 0.15], [0.0, 0.0, 0.0], [0.075, 0.0, 0.0]]))
    np.testing.assert_allclose(e.signed_distance(pts), [0.05, -0.075, 0.0], atol=1e-12)
    grid = np.zeros((4, 5, 3))
    assert ellipsoid_signed_distance(grid, [0.1, 0.2, 0.3])[0].shape == (4, 5)


def test_bad_input():
    with pytest.raises(KnitcapError, match="finite"):
        ellipsoid_signed_distance([[np.nan, 0, 0]], [1, 1, 1])
    with pytest.raises(KnitcapError, match="semi-axes"):
        ellipsoid_signed_distance([[0, 0, 0]], [1, 0, 1])
    with pytest.raises(KnitcapError, match="shape"):
        ellipsoid_signed_distance([[0, 0]], [1, 1, 1])


# ------------------------------------------------------------------ the batched mirror
@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.02, 0.3), min_size=3, max_size=3),
    st.integers(0, 2**31 - 1),
)
def test_batch_distance_equals_the_single_bisection(axes, seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 0.15, size=(3, 200, 3))
    pts[:, :20, 0] = 0.0  # on a coordinate plane
    pts[:, 20:30, 2] = 0.0
    pts[:, 30:50] *= 0.05  # deep inside
    e = np.array([axes, axes[::-1], [axes[1], axes[0], axes[2]]])
    got = batch_ellipsoid_signed_distance(pts, e)
    assert got.shape == (3, 200)
    for k in range(3):
        ref, _ = ellipsoid_signed_distance(pts[k], e[k])
        assert np.allclose(got[k], ref, atol=1e-10)


@pytest.mark.parametrize("e", AXES, ids=lambda e: "x".join(f"{v:g}" for v in e))
def test_batch_distance_against_brute_force(e):
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(2, 300, 3)) * e * 1.2
    pts[:, :30, 1] = 0
    pts[:, 30:40] *= 0.1
    got = batch_ellipsoid_signed_distance(pts, np.stack([e, e]))
    brute, _ = cKDTree(dense_surface(e)).query(pts.reshape(-1, 3))
    spacing = np.pi * e.max() / 500
    assert np.max(np.abs(np.abs(got.ravel()) - brute)) < spacing
    assert np.all(np.abs(got.ravel()) <= brute + 1e-12)
    inside = np.sum((pts / e) ** 2, axis=2) < 1
    assert np.all((got < 0) == inside)


def test_batch_bad_input():
    with pytest.raises(KnitcapError, match="semi-axes"):
        batch_ellipsoid_signed_distance(np.zeros((1, 2, 3)), [[1, 0, 1]])
    with pytest.raises(KnitcapError, match="shape"):
        batch_ellipsoid_signed_distance(np.zeros((2, 2, 3)), [[1, 1, 1]])
    with pytest.raises(KnitcapError, match="finite"):
        batch_ellipsoid_signed_distance(np.full((1, 2, 3), np.nan), [[1, 1, 1]])
