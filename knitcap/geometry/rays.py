"""Rays against ellipsoids: the point of a ray nearest an ellipsoid's centre in its scaled metric.

For an ellipsoid with centre C, rotation R (head -> world) and semi-axes (a, b, c), a point x of
the world has local coordinates l = R^T (x - C) and scaled coordinates l / (a, b, c); the ellipsoid
is the unit sphere of the scaled coordinates. A ray o + t d (|d| = 1) is, in scaled coordinates,
the line o_s + t d_s, whose point nearest the scaled origin is at t* = -(o_s . d_s) / (d_s . d_s)
(the minimum of a quadratic in t), and the ray meets the ellipsoid if and only if that point's
scaled radius s is below 1. Both :mod:`knitcap.head.silhouette` (how deep a candidate crosses rays
that saw past the head) and :mod:`knitcap.head.outline` (how far a candidate is from touching the
rays that graze the head) are built on this.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def nearest_on_rays(
    origin: ArrayLike,
    directions: ArrayLike,
    centers: FloatArray,
    rots: FloatArray,
    axes: FloatArray,
    *,
    t_max: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """For k ellipsoids (``centers`` (k, 3), ``rots`` (k, 3, 3) head -> world, ``axes`` (k, 3)) and m
    rays from ``origin`` along unit ``directions`` (m, 3): t* (k, m; clipped to [0, ``t_max``] (m,)
    when given), the nearest point q in each ellipsoid's local frame (k, m, 3), its scaled radius
    s (k, m) and the local directions (k, m, 3)."""
    o = np.einsum("kj,kji->ki", np.asarray(origin, float)[None] - centers, rots)  # origin, local
    d = np.einsum("mj,kji->kmi", np.asarray(directions, float), rots)  # (k, m, 3)
    inv = 1.0 / axes[:, None, :]
    os_ = o[:, None, :] * inv
    ds = d * inv
    t = -np.sum(os_ * ds, axis=2) / np.sum(ds * ds, axis=2)
    if t_max is not None:
        t = np.clip(t, 0.0, np.asarray(t_max, float)[None, :])
    q = o[:, None, :] + t[..., None] * d
    s = np.linalg.norm(os_ + t[..., None] * ds, axis=2)
    return t, q, s, d
