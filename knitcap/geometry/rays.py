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
    t, q, s, d = nearest_on_rays_parts(origin, directions, centers, rots, axes, t_max=t_max)
    return t, np.stack(q, axis=-1), s, np.stack(d, axis=-1)


def nearest_on_rays_parts(
    origin: ArrayLike,
    directions: ArrayLike,
    centers: FloatArray,
    rots: FloatArray,
    axes: FloatArray,
    *,
    t_max: ArrayLike | None = None,
) -> tuple[FloatArray, tuple[FloatArray, ...], FloatArray, tuple[FloatArray, ...]]:
    """:func:`nearest_on_rays` with q and the local directions as their three coordinates, each a
    contiguous (k, m) array: the form the fit's objective reads, ten times faster than the (k, m, 3)
    arrays of an ``einsum`` over strided axes (the same operations in the same order, so the same
    bits: ``tests/test_geometry_rays.py``)."""
    dirs = np.asarray(directions, float)
    o = np.einsum("kj,kji->ki", np.asarray(origin, float)[None] - centers, rots)  # origin, local (k, 3)
    dc = [np.ascontiguousarray(dirs[:, j])[None, :] for j in range(3)]  # (1, m) each
    d = tuple(
        dc[0] * rots[:, 0, i, None] + dc[1] * rots[:, 1, i, None] + dc[2] * rots[:, 2, i, None]
        for i in range(3)
    )
    inv = [1.0 / axes[:, i, None] for i in range(3)]  # (k, 1) each
    os_ = [o[:, i, None] * inv[i] for i in range(3)]
    ds = [d[i] * inv[i] for i in range(3)]
    t = -(os_[0] * ds[0] + os_[1] * ds[1] + os_[2] * ds[2]) / (ds[0] * ds[0] + ds[1] * ds[1] + ds[2] * ds[2])
    if t_max is not None:
        t = np.clip(t, 0.0, np.asarray(t_max, float)[None, :])
    q = tuple(o[:, i, None] + t * d[i] for i in range(3))
    r = [os_[i] + t * ds[i] for i in range(3)]
    s = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    return t, q, s, d
