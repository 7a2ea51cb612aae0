"""knitcap.geometry.rays against a dense sampling of each ray (an independent computation)."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from knitcap.geometry.ellipsoid import rotation_from_angles
from knitcap.geometry.rays import nearest_on_rays

angle = st.floats(-3.0, 3.0)


@settings(max_examples=40, deadline=None)
@given(al=angle, be=angle, ga=angle, seed=st.integers(0, 10**6), clip=st.booleans())
@example(al=0.0, be=0.0, ga=2.0, seed=455, clip=False)  # a grid step off the minimum by 1.6e-6
def test_nearest_point_minimises_the_scaled_radius_along_the_ray(al, be, ga, seed, clip):
    """Against a dense grid of each ray, zoomed in three times between the grid points beside the
    grid's minimum (the scaled radius is convex along a ray), to a step of about 1e-13 m."""
    rng = np.random.default_rng(seed)
    center = rng.normal(0.0, 0.05, 3)
    rot = rotation_from_angles(al, be, ga)
    axes = rng.uniform(0.05, 0.15, 3)
    origin = rng.normal(0.0, 0.5, 3)
    d = rng.normal(0.0, 1.0, (5, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_max = rng.uniform(0.1, 1.5, 5) if clip else None
    t, q, s, dl = nearest_on_rays(origin, d, center[None], rot[None], axes[None], t_max=t_max)
    for j in range(5):
        hi = t_max[j] if clip else 3.0
        lo = 0.0 if clip else -3.0

        def radius(tt, j=j):
            pts = origin + np.multiply.outer(tt, d[j])
            return np.linalg.norm(((pts - center) @ rot) / axes, axis=-1)

        ts = np.linspace(lo, hi, 60001)
        grid = radius(ts)
        k = int(np.argmin(grid))
        assert s[0, j] <= grid[k] + 1e-12  # never above the brute force
        for _ in range(3):  # zoom in: the grid points beside the minimum, 2,001 points between them
            ts = np.linspace(ts[max(k - 1, 0)], ts[min(k + 1, ts.size - 1)], 2001)
            grid = radius(ts)
            k = int(np.argmin(grid))
        t_ref = float(ts[k])
        r_ref = float(radius(t_ref))
        assert abs(s[0, j] - r_ref) < 1e-9
        assert abs(t[0, j] - t_ref) < 1e-6 or abs(float(radius(t[0, j])) - r_ref) < 1e-12
        # q is the local point of the ray at t, and dl the local direction
        assert np.allclose(q[0, j], (origin + t[0, j] * d[j] - center) @ rot, atol=1e-12)
        assert np.allclose(dl[0, j], d[j] @ rot, atol=1e-12)


def _einsum_reference(origin, directions, centers, rots, axes, t_max):
    """The (k, m, 3) formulation by einsum (the version before nearest_on_rays_parts)."""
    o = np.einsum("kj,kji->ki", np.asarray(origin, float)[None] - centers, rots)
    d = np.einsum("mj,kji->kmi", np.asarray(directions, float), rots)
    inv = 1.0 / axes[:, None, :]
    os_, ds = o[:, None, :] * inv, d * inv
    t = -np.sum(os_ * ds, axis=2) / np.sum(ds * ds, axis=2)
    if t_max is not None:
        t = np.clip(t, 0.0, np.asarray(t_max, float)[None, :])
    q = o[:, None, :] + t[..., None] * d
    s = np.linalg.norm(os_ + t[..., None] * ds, axis=2)
    return t, q, s, d


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), k=st.integers(1, 9), m=st.integers(1, 400), clip=st.booleans())
def test_parts_are_the_einsum_formulation_bit_for_bit(seed, k, m, clip):
    rng = np.random.default_rng(seed)
    origin = rng.normal(0.0, 0.5, 3)
    d = rng.normal(0.0, 1.0, (m, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centers = rng.normal(0.0, 0.05, (k, 3))
    rots = np.stack([rotation_from_angles(*rng.uniform(-3, 3, 3)) for _ in range(k)])
    axes = rng.uniform(0.05, 0.15, (k, 3))
    t_max = rng.uniform(0.1, 1.5, m) if clip else None
    want = _einsum_reference(origin, d, centers, rots, axes, t_max)
    got = nearest_on_rays(origin, d, centers, rots, axes, t_max=t_max)
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape and np.array_equal(g, w)
