"""Head-centric spherical coordinates (theta, phi, Delta) of paper §IV, eq. (2).

    Q = C ± (a + Δ) sinθ cosφ u − (b + Δ) cosθ v + (c + Δ) sinθ sinφ w            (2)

theta in [0, pi] is the angle between -v and the position vector of the hand w.r.t. C: it runs
from the back pole (theta = 0, Q = C - (b + Δ) v) to the front pole (theta = pi). phi in [0, pi/2]
is the angle of the position vector's projection on the uw-plane from -u or +u: phi = 0 is the
ear-level equator, phi = pi/2 the top. Delta is the fingertip distance from the ellipsoid (the
coordinates are those of the ellipsoid with semi-axes a + Δ, b + Δ, c + Δ). The sign ± is
``side``: +1 for the hand on the head's +u side ("right"), -1 for the -u side ("left").

Everything here works in the head frame (origin C, axes u, v, w); the world versions apply
:meth:`~knitcap.geometry.ellipsoid.Ellipsoid.to_world`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]

RIGHT = 1
LEFT = -1
DELTA_DEFAULT = 0.01  # m, the paper's fingertip distance from the head model


def _check_side(side: int) -> float:
    if side not in (LEFT, RIGHT):
        raise KnitcapError(f"side must be +1 (right, +u) or -1 (left, -u), got {side}")
    return float(side)


def offset_semi_axes(semi_axes: ArrayLike, delta: float) -> FloatArray:
    """(a + Δ, b + Δ, c + Δ), checked to be positive."""
    e = np.asarray(semi_axes, dtype=float) + float(delta)
    if not np.isfinite(delta) or np.any(e <= 0):
        raise KnitcapError(f"Delta = {delta} m makes a semi-axis of the offset ellipsoid <= 0")
    return e


def position_local(
    semi_axes: ArrayLike, theta: ArrayLike, phi: ArrayLike, delta: float, side: int
) -> FloatArray:
    """Eq. (2) in the head frame: (..., 3) hand positions relative to C along (u, v, w)."""
    s = _check_side(side)
    A, B, C = offset_semi_axes(semi_axes, delta)
    t = np.asarray(theta, dtype=float)
    p = np.asarray(phi, dtype=float)
    return np.stack([s * A * np.sin(t) * np.cos(p), -B * np.cos(t), C * np.sin(t) * np.sin(p)], axis=-1)


def hand_position(
    ellipsoid: Ellipsoid, theta: ArrayLike, phi: ArrayLike, delta: float = DELTA_DEFAULT, side: int = RIGHT
) -> FloatArray:
    """Eq. (2): the world position Q of one hand at (theta, phi, Delta)."""
    return ellipsoid.to_world(position_local(ellipsoid.semi_axes, theta, phi, delta, side))


def partials_local(
    semi_axes: ArrayLike, theta: ArrayLike, phi: ArrayLike, delta: float, side: int
) -> tuple[FloatArray, FloatArray]:
    """dQ/dtheta and dQ/dphi of eq. (2) in the head frame, each (..., 3)."""
    s = _check_side(side)
    A, B, C = offset_semi_axes(semi_axes, delta)
    t = np.asarray(theta, dtype=float)
    p = np.asarray(phi, dtype=float)
    d_theta = np.stack(
        [s * A * np.cos(t) * np.cos(p), B * np.sin(t) + 0 * p, C * np.cos(t) * np.sin(p)], axis=-1
    )
    d_phi = np.stack([-s * A * np.sin(t) * np.sin(p), 0 * t * p, C * np.sin(t) * np.cos(p)], axis=-1)
    return d_theta, d_phi


def spherical_from_local(
    semi_axes: ArrayLike, local: ArrayLike, delta: float = DELTA_DEFAULT
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The inverse of eq. (2) where it is defined.

    Returns ``(theta, phi, side, rho)``: ``rho`` is the point's scale relative to the offset
    ellipsoid (1 on it); theta and phi are the angles of the point scaled onto it; ``side`` is +1
    or -1 (+1 on the vw-plane). phi is NaN at the poles (theta = 0 or pi), where every phi gives
    the same point; phi < 0 means a point below the ear-level plane, outside the policy space.
    """
    A, B, C = offset_semi_axes(semi_axes, delta)
    x = np.asarray(local, dtype=float)
    q = x / np.array([A, B, C])
    rho = np.linalg.norm(q, axis=-1)
    if np.any(rho == 0):
        raise KnitcapError("the centre C has no spherical coordinates")
    qn = q / rho[..., None]
    theta = np.arccos(np.clip(-qn[..., 1], -1.0, 1.0))
    side = np.where(qn[..., 0] < 0, float(LEFT), float(RIGHT))
    horizontal = np.hypot(qn[..., 0], qn[..., 2])
    with np.errstate(invalid="ignore"):
        phi = np.where(horizontal > 1e-12, np.arctan2(qn[..., 2], np.abs(qn[..., 0])), np.nan)
    return theta, phi, side, rho


def spherical_from_position(
    ellipsoid: Ellipsoid, position: ArrayLike, delta: float = DELTA_DEFAULT
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The inverse of eq. (2) for world positions; see :func:`spherical_from_local`."""
    return spherical_from_local(ellipsoid.semi_axes, ellipsoid.to_local(position), delta)
