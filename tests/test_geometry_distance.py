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


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 8), n=st.integers(1, 300), weighted=st.booleans())
def test_refine_objective_is_the_einsum_and_batch_distance_bit_for_bit(seed, k, n, weighted):
    """head.refine.mean_squared_distance builds the local coordinates one axis at a time and calls
    the solver on them; it must give the bits of the (k, n, 3) formulation it replaced."""
    from knitcap.geometry.ellipsoid import rotation_from_angles
    from knitcap.head.refine import mean_squared_distance

    rng = np.random.default_rng(seed)
    pts = rng.normal(0.0, 0.1, (n, 3))
    centers = rng.normal(0.0, 0.02, (k, 3))
    rots = np.stack([rotation_from_angles(*rng.uniform(-3, 3, 3)) for _ in range(k)])
    axes = rng.uniform(0.05, 0.15, (k, 3))
    w = rng.uniform(0.0, 2.0, n) if weighted else None
    local = np.einsum("knj,kji->kni", pts[None] - centers[:, None, :], rots)
    d = batch_ellipsoid_signed_distance(local, axes)
    want = np.mean(d * d, axis=1) if w is None else (d * d) @ w / np.sum(w)
    assert np.array_equal(mean_squared_distance(pts, centers, rots, axes, weights=w), want)


def _plain_newton(pts, e, iterations=60):
    """The solver as plain expressions (the version before the in-place iteration), the reference."""
    y = [np.abs(pts[..., i]) for i in range(3)]  # (k, n) each
    ei = [e[:, i : i + 1] for i in range(3)]  # (k, 1) each
    e2 = [x * x for x in ei]
    ey2 = [(ei[i] * y[i]) ** 2 for i in range(3)]
    emin2 = np.minimum(np.minimum(e2[0], e2[1]), e2[2])
    t = np.maximum(np.maximum(ei[0] * y[0] - e2[0], ei[1] * y[1] - e2[1]), ei[2] * y[2] - e2[2])
    t = np.maximum(t, -emin2 * (1 - 1e-12))  # a lower bound of the root
    for _ in range(iterations):
        d0, d1, d2 = t + e2[0], t + e2[1], t + e2[2]
        q0, q1, q2 = ey2[0] / (d0 * d0), ey2[1] / (d1 * d1), ey2[2] / (d2 * d2)
        f = q0 + q1 + q2 - 1.0
        fp = -2.0 * (q0 / d0 + q1 / d1 + q2 / d2)
        step = np.where((f > 0) & (fp < 0), -f / np.where(fp < 0, fp, -1.0), 0.0)
        t = t + step
        if not np.any(step > 1e-15 * np.maximum(1.0, np.abs(t))):
            break
    x = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            den = t + e2[i]
            x.append(np.where(den > 0, e2[i] * y[i] / den, 0.0))
    # Degenerate case (a point on the plane of the smallest axis, deep inside): the root sits at the
    # bound -min e_i^2 and that coordinate comes from the surface equation.
    m = np.argmin(e, axis=1)
    deg = (t + emin2) <= 1e-9 * emin2
    if np.any(deg):
        for i in range(3):
            sel = deg & (m[:, None] == i)
            if np.any(sel):
                others = sum((x[j] / ei[j]) ** 2 for j in range(3) if j != i)
                fill = np.broadcast_to(ei[i], sel.shape) * np.sqrt(np.clip(1.0 - others, 0.0, None))
                x[i] = np.where(sel, fill, x[i])
    dist = np.sqrt((y[0] - x[0]) ** 2 + (y[1] - x[1]) ** 2 + (y[2] - x[2]) ** 2)
    inside = (y[0] / ei[0]) ** 2 + (y[1] / ei[1]) ** 2 + (y[2] / ei[2]) ** 2 < 1.0
    return np.where(inside, -dist, dist)


@settings(max_examples=60, deadline=None)
@given(axes=st.lists(st.floats(0.02, 0.3), min_size=3, max_size=3), seed=st.integers(0, 2**31 - 1))
def test_in_place_newton_is_the_plain_expressions_bit_for_bit(axes, seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 0.15, size=(3, 120, 3))
    pts[:, :15, 0] = 0.0  # on coordinate planes, on an axis, at the centre, deep inside
    pts[:, 15:25, 2] = 0.0
    pts[:, 25:30, :2] = 0.0
    pts[:, 30, :] = 0.0
    pts[:, 31:50] *= 0.05
    e = np.array([axes, axes[::-1], [axes[1], axes[0], axes[2]]])
    with np.errstate(all="ignore"):
        want = _plain_newton(pts, e)
        got = batch_ellipsoid_signed_distance(pts, e)
    assert np.array_equal(got, want, equal_nan=True)
