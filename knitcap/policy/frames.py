"""Tangent hand frames of paper §IV, eqs. (3) and (4).

    o = -dQ/dphi / |dQ/dphi| = [± (a+Δ) sinθ sinφ u − (c+Δ) sinθ cosφ w] / |.|         (3)
    p =  dQ/dtheta / |dQ/dtheta| = [± (a+Δ) cosθ cosφ u + (b+Δ) sinθ v + (c+Δ) cosθ sinφ w] / |.|   (4)
    n = o × p

o (the orientation vector) and p (the pull vector, along the meridian from the back to the
front pole) span the tangent plane of the offset ellipsoid at Q. On a non-spherical ellipsoid they
are not quite orthogonal; "the vectors o and p can be made perfectly orthogonal by rotating them
in opposite directions about n": with the unit bisectors m+ = (o + p)/|o + p| and
m- = (o - p)/|o - p| (orthogonal, since |o| = |p| = 1),

    o' = (m+ + m-)/√2,   p' = (m+ - m-)/√2,

which turns o and p by the same angle (pi/2 - angle(o, p))/2 in opposite senses about n, leaving
their bisector and n in place. (o', p', n) is then a right-handed orthonormal frame.

The poles: dQ/dphi vanishes at theta = 0 and pi, but its direction does not depend on theta
(eq. 3 carries sinθ as a common factor), so o is taken from ± (a+Δ) sinφ u − (c+Δ) cosφ w, which
is continuous through the poles. Neither that vector nor dQ/dtheta is ever zero, and they are
never parallel, so the frame is defined and smooth everywhere on [0, pi] x [0, pi/2].

Handedness: the two hands' o and p are mirror images in the vw-plane; since n = o × p, the right
hand's n points away from the head and the left hand's towards it (the mirror image of a
right-handed frame, made right-handed again).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.policy.coordinates import _check_side, offset_semi_axes

FloatArray = NDArray[np.float64]


def _unit(x: FloatArray) -> FloatArray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def raw_vectors_local(
    semi_axes: ArrayLike, theta: ArrayLike, phi: ArrayLike, delta: float, side: int
) -> tuple[FloatArray, FloatArray]:
    """Unit o and p of eqs. (3), (4) before orthogonalisation, in the head frame."""
    s = _check_side(side)
    A, B, C = offset_semi_axes(semi_axes, delta)
    t = np.asarray(theta, dtype=float)
    p = np.asarray(phi, dtype=float)
    t, p = np.broadcast_arrays(t, p)
    o_raw = np.stack([s * A * np.sin(p), np.zeros_like(t), -C * np.cos(p)], axis=-1)
    p_raw = np.stack([s * A * np.cos(t) * np.cos(p), B * np.sin(t), C * np.cos(t) * np.sin(p)], axis=-1)
    return _unit(o_raw), _unit(p_raw)


def orthogonalise(o: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotate unit o and p by equal and opposite angles about their normal so that they become
    orthogonal; returns (o', p', n) with n = o' × p'."""
    m_plus = _unit(o + p)
    m_minus = _unit(o - p)
    o2 = (m_plus + m_minus) / np.sqrt(2.0)
    p2 = (m_plus - m_minus) / np.sqrt(2.0)
    return o2, p2, np.cross(o2, p2)


def tangent_frames_local(
    semi_axes: ArrayLike, theta: ArrayLike, phi: ArrayLike, delta: float, side: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Orthonormal (o, p, n) of eqs. (3), (4) at (theta, phi) in the head frame, each (..., 3)."""
    o, p = raw_vectors_local(semi_axes, theta, phi, delta, side)
    return orthogonalise(o, p)
