"""Step (c) of paper §III-A: the tilt alpha about u by a cylinder fit around the nose.

"We fit a cylinder with a fixed radius to the points within a defined region around the nose. To
this end, we vary both the shift of the cylinder along v and the rotation about u, and set alpha to
the rotation angle that minimizes the mean squared distance of the points from the cylinder."

The cylinder's axis lies in the symmetry plane, along w(alpha) = (0, -sin alpha, cos alpha) in the
frame (u, v, up) of the symmetry plane, passing ``shift`` metres behind the nose tip along v. The
distance of a point from it is | distance to the axis - radius |. Both parameters are searched on a
grid (exhaustive, so the minimum found is the grid's global minimum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TiltResult:
    """alpha (rad; positive tilts the face upwards), the best shift (m) and its mean squared
    distance (m^2), and how many points were fitted."""

    alpha: float
    shift: float
    mse: float
    n_points: int


def cylinder_mse(local: ArrayLike, alphas: ArrayLike, shifts: ArrayLike, radius: float) -> FloatArray:
    """Mean squared distance of points (n x 3, coordinates (u, v, up) relative to the nose tip) from
    the cylinders of fixed ``radius`` for every (alpha, shift) pair: an array (len(alphas), len(shifts))."""
    q = np.asarray(local, float)
    al = np.asarray(alphas, float)
    sh = np.asarray(shifts, float)
    out = np.empty((len(al), len(sh)))
    u2 = q[None, :, 0] ** 2  # the squared distance along the axis's normal u: the same for every alpha
    # one (shifts x points) buffer, worked in place: the arithmetic of
    # mean((sqrt(u2 + (across + shift)^2) - radius)^2) in its order (the same bits), without five
    # temporaries of that size per alpha, whose allocation cost more than the arithmetic
    buf = np.empty((len(sh), len(q)))
    for i, a in enumerate(al):
        # a point's coordinate along v(alpha), across the axis in the symmetry plane; the axis
        # passes ``shift`` behind the nose tip along v(alpha)
        across = q[:, 1] * math.cos(a) + q[:, 2] * math.sin(a)
        np.add(across[None, :], sh[:, None], out=buf)
        np.square(buf, out=buf)
        np.add(u2, buf, out=buf)
        np.sqrt(buf, out=buf)
        np.subtract(buf, radius, out=buf)
        np.square(buf, out=buf)
        out[i] = np.mean(buf, axis=1)
    return out


def fit_tilt(
    points: ArrayLike,
    nose_tip: ArrayLike,
    normal: ArrayLike,
    *,
    radius: float = 0.08,
    region: float = 0.07,
    alpha_range_deg: float = 40.0,
    alpha_step_deg: float = 0.5,
    shift_step: float = 0.001,
    max_points: int = 1500,
) -> TiltResult:
    """alpha by the fixed-radius cylinder fit to the points within ``region`` metres of the nose
    tip (paper §III-A); ``normal`` is the symmetry plane's unit normal u (horizontal)."""
    p = np.asarray(points, float)
    nose = np.asarray(nose_tip, float)
    u = np.asarray(normal, float)
    up = np.array([0.0, 0.0, 1.0])
    u = u - (u @ up) * up
    if np.linalg.norm(u) < 1e-9:
        raise KnitcapError("the symmetry plane is horizontal; the head cannot be upright")
    u /= np.linalg.norm(u)
    v = np.cross(up, u)
    rel = p - nose
    near = np.linalg.norm(rel, axis=1) < region
    if near.sum() < 30:
        raise KnitcapError(f"too few points around the nose for the tilt fit ({int(near.sum())})")
    sel = np.flatnonzero(near)
    if len(sel) > max_points:  # an even subsample: every k-th point
        sel = sel[:: math.ceil(len(sel) / max_points)]
    local = np.stack([rel[sel] @ u, rel[sel] @ v, rel[sel] @ up], axis=1)
    alphas = np.radians(np.arange(-alpha_range_deg, alpha_range_deg + 1e-9, alpha_step_deg))
    shifts = np.arange(radius - 0.03, radius + 0.03 + 1e-12, shift_step)
    mse = cylinder_mse(local, alphas, shifts, radius)
    i, j = np.unravel_index(int(np.argmin(mse)), mse.shape)
    return TiltResult(
        alpha=float(alphas[i]), shift=float(shifts[j]), mse=float(mse[i, j]), n_points=int(near.sum())
    )


def tilt_frame(normal: ArrayLike, alpha: float) -> FloatArray:
    """The head rotation (columns u, v, w) for the symmetry plane normal u (horizontal) and the tilt
    alpha about u: Rz(gamma) Rx(alpha) with beta = 0 (paper §III-A)."""
    u = np.asarray(normal, float).copy()
    u[2] = 0.0
    u /= np.linalg.norm(u)
    up = np.array([0.0, 0.0, 1.0])
    v0 = np.cross(up, u)
    c, s = math.cos(alpha), math.sin(alpha)
    v = c * v0 + s * up
    w = -s * v0 + c * up
    return np.stack([u, v, w], axis=1)
