"""Safety constraints on the hand poses (paper §IV), all smooth, all parameters.

The paper names four constraints and leaves their details open ("out of the scope of the
paper"). Ours, applied in this order to the tangent frames of eqs. (3), (4) (see
``docs/constraints.md`` for the figure):

1. **Pull vector up, at the back** (``max_pull_up``, default 50°). Where p points upwards (the
   back of the head, theta < pi/2) its elevation above the head's horizontal uv-plane is limited.
   The frame is turned about n, so o and p stay in the tangent plane and the palm stays tangential
   to the head (no robot-head collision).
2. **Pull vector down, at the front** (``max_pull_down``, default 60°). Where p points
   downwards (the face) its depression is limited by turning p about o, which leaves o exactly
   unchanged (the paper: "the orientation vector remains essentially unchanged"); p and n tilt away
   from the head.
3. **Horizontal angle between the forearms** (``max_forearm_angle``, default 120°). A forearm
   trails its hand along -p (the wrist behind the fingertips, as behind Paul's approach vector).
   The angle between the two forearms' projections on the horizontal plane is limited by yawing
   both hand frames about w by equal and opposite angles towards the direction of travel +v.
4. **Hands apart** (``min_hand_distance``, default 0.05 m). Eq. (2) places the hands at u-offsets
   ±(a+Δ) sinθ cosφ, which meet at the poles and at the top. Each hand's u-offset is kept at
   least half the minimum distance, so the hands move apart sideways, smoothly; the other
   coordinates and the orientation are untouched.

Every limit is a C¹ soft clamp (:func:`soft_max`) with a blend half-width (``blend_angle``,
``blend_distance``): the pose changes continuously with a continuous first derivative, and is
exactly the paper's pose wherever the limits are not approached. Angles are elevations w.r.t. the
head's uv-plane (the head is upright, beta = 0, so w is the vertical of the robot's world up to
the small tilt alpha).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


def soft_max(x: ArrayLike, floor: float, half_width: float) -> FloatArray:
    """A C¹ max(x, floor): x above floor + h, floor below floor - h, the quadratic
    x + (floor + h - x)^2 / (4h) between. Never below ``floor``."""
    x = np.asarray(x, dtype=float)
    h = float(half_width)
    if h <= 0:
        return np.maximum(x, floor)
    blend = x + (floor + h - x) ** 2 / (4.0 * h)
    return np.where(x >= floor + h, x, np.where(x <= floor - h, floor, blend))


def soft_min(x: ArrayLike, ceiling: float, half_width: float) -> FloatArray:
    """A C¹ min(x, ceiling), the mirror image of :func:`soft_max`."""
    return -soft_max(-np.asarray(x, dtype=float), -ceiling, half_width)


@dataclass(frozen=True)
class Constraints:
    """The constraint parameters (SI units: metres and radians)."""

    min_hand_distance: float = 0.05
    max_pull_up: float = float(np.radians(50.0))
    max_pull_down: float = float(np.radians(60.0))
    max_forearm_angle: float = float(np.radians(120.0))
    blend_angle: float = float(np.radians(8.0))
    blend_distance: float = 0.01
    enabled: bool = True

    def __post_init__(self) -> None:
        checks = {
            "min_hand_distance": (0.0, 1.0),
            "max_pull_up": (0.0, np.pi / 2),
            "max_pull_down": (0.0, np.pi / 2),
            "max_forearm_angle": (0.0, np.pi),
            "blend_angle": (0.0, np.pi / 8),
            "blend_distance": (0.0, 0.1),
        }
        for name, (lo, hi) in checks.items():
            value = getattr(self, name)
            if not (np.isfinite(value) and lo <= value <= hi):
                raise KnitcapError(f"constraint {name} = {value} is outside [{lo:.4g}, {hi:.4g}]")
        if self.max_pull_up - self.blend_angle <= 0 or self.max_pull_down - self.blend_angle <= 0:
            raise KnitcapError("pull-vector limits must exceed blend_angle")
        if self.max_forearm_angle / 2 - self.blend_angle <= 0:
            raise KnitcapError("max_forearm_angle / 2 must exceed blend_angle")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def none(cls) -> Constraints:
        """No constraint at all: the pure eqs. (2)-(4)."""
        return cls(enabled=False)


def _rotate(vec: FloatArray, axis: FloatArray, angle: FloatArray) -> FloatArray:
    """Rodrigues' rotation of vectors (..., 3) about unit axes (..., 3) by angles (...)."""
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    dot = np.sum(axis * vec, axis=-1, keepdims=True)
    return vec * c + np.cross(axis, vec) * s + axis * dot * (1.0 - c)


def _signed_angle_to(
    sin_target: FloatArray, along: FloatArray, across: FloatArray, sign: ArrayLike
) -> FloatArray:
    """The angle x with cos(x)*along + sin(x)*across = sin_target, of the given sign (+1 or -1)
    and the smallest magnitude. Fixing the sense of the turn (rather than taking whichever root
    is smaller) keeps the choice continuous where the two roots tie, as at the poles."""
    r = np.hypot(along, across)
    x0 = np.arctan2(across, along)
    ratio = np.clip(sin_target / np.where(r > 0, r, 1.0), -1.0, 1.0)
    d = np.arccos(ratio)
    cand = np.stack([x0 + d, x0 - d], axis=-1)
    cand = (cand + np.pi) % (2 * np.pi) - np.pi
    sgn = np.broadcast_to(np.asarray(sign, dtype=float), cand.shape[:-1])[..., None]
    magnitude = np.where(cand * sgn >= -1e-15, np.abs(cand), np.inf)
    pick = np.argmin(magnitude, axis=-1)
    return np.take_along_axis(cand, pick[..., None], axis=-1)[..., 0]


def limit_pull_up(
    o: FloatArray, p: FloatArray, n: FloatArray, cons: Constraints
) -> tuple[FloatArray, FloatArray]:
    """Constraint 1: turn (o, p) about n until p's elevation is softly at most max_pull_up.
    p turns towards +o (o points down the head towards ear level), so psi <= 0."""
    elevation = np.arcsin(np.clip(p[..., 2], -1.0, 1.0))
    target = soft_min(elevation, cons.max_pull_up, cons.blend_angle)
    # p(psi) = cos(psi) p - sin(psi) o  (rotation about n);  elevation: p(psi)_w = sin(target)
    psi = _signed_angle_to(np.sin(target), p[..., 2], -o[..., 2], -1.0)
    psi = np.where(target < elevation, psi, 0.0)
    return _rotate(o, n, psi), _rotate(p, n, psi)


def limit_pull_down(
    o: FloatArray, p: FloatArray, n: FloatArray, cons: Constraints, side: int
) -> tuple[FloatArray, FloatArray]:
    """Constraint 2: turn (p, n) about o until p's depression is softly at most max_pull_down.
    p tilts away from the head: towards +n for the right hand (whose n points out), -n for the left."""
    elevation = np.arcsin(np.clip(p[..., 2], -1.0, 1.0))
    target = soft_max(elevation, -cons.max_pull_down, cons.blend_angle)
    # p(chi) = cos(chi) p + sin(chi) n  (rotation about o)
    chi = _signed_angle_to(np.sin(target), p[..., 2], n[..., 2], float(side))
    chi = np.where(target > elevation, chi, 0.0)
    return _rotate(p, o, chi), _rotate(n, o, chi)


def forearm_half_angle(p: FloatArray) -> FloatArray:
    """Half the horizontal angle between the forearms of mirror-symmetric hands: the angle of p's
    horizontal projection (u, v components) from +v."""
    return np.arctan2(np.abs(p[..., 0]), p[..., 1])


def limit_forearm_angle(
    o: FloatArray, p: FloatArray, n: FloatArray, cons: Constraints
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constraint 3: yaw the frame about w so that the forearms' horizontal angle is softly at
    most max_forearm_angle."""
    zeta = forearm_half_angle(p)
    target = soft_min(zeta, cons.max_forearm_angle / 2, cons.blend_angle)
    yaw = np.sign(p[..., 0]) * (zeta - target)
    w = np.zeros_like(p)
    w[..., 2] = 1.0
    return _rotate(o, w, yaw), _rotate(p, w, yaw), _rotate(n, w, yaw)


def apply_orientation_limits(
    o: FloatArray, p: FloatArray, n: FloatArray, cons: Constraints, side: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constraints 1-3 on the head-frame frames (o, p, n) of the hand on ``side``; returns a
    right-handed orthonormal frame."""
    if not cons.enabled:
        return o, p, n
    o, p = limit_pull_up(o, p, n, cons)
    p, n = limit_pull_down(o, p, n, cons, side)
    return limit_forearm_angle(o, p, n, cons)


def separate_hands(local_positions: FloatArray, side: int, cons: Constraints) -> FloatArray:
    """Constraint 4: keep the hand's u-offset softly at least min_hand_distance / 2 (head frame)."""
    if not cons.enabled or cons.min_hand_distance == 0:
        return local_positions
    out = np.array(local_positions, dtype=float, copy=True)
    offset = soft_max(side * out[..., 0], cons.min_hand_distance / 2, cons.blend_distance)
    out[..., 0] = side * offset
    return out
