"""knitcap.geometry.rays against a dense sampling of each ray (an independent computation)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.geometry.ellipsoid import rotation_from_angles
from knitcap.geometry.rays import nearest_on_rays

angle = st.floats(-3.0, 3.0)


@settings(max_examples=40, deadline=None)
@given(al=angle, be=angle, ga=angle, seed=st.integers(0, 10**6), clip=st.booleans())
def test_nearest_point_minimises_the_scaled_radius_along_the_ray(al, be, ga, seed, clip):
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
        ts = np.linspace(lo, hi, 60001)
        pts = origin + ts[:, None] * d[j]
        radius = np.linalg.norm(((pts - center) @ rot) / axes, axis=1)
        k = int(np.argmin(radius))
        assert abs(s[0, j] - radius[k]) < 1e-6
        assert abs(t[0, j] - ts[k]) < 1e-3 or abs(radius[k] - s[0, j]) < 1e-9
        # q is the local point of the ray at t, and dl the local direction
        assert np.allclose(q[0, j], (origin + t[0, j] * d[j] - center) @ rot, atol=1e-12)
        assert np.allclose(dl[0, j], d[j] @ rot, atol=1e-12)
