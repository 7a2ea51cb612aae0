"""Timed poses of both hands: a policy executed on a head model (paper §IV).

``DualArmTrajectory.from_policy(ellipsoid, policy, duration, samples)`` samples theta evenly in
[0, pi] (time runs linearly in theta, t = duration * theta / pi), takes phi = B(theta) from the
policy, and gives each hand its position (eq. 2) and its orthonormal frame (eqs. 3, 4), with the
safety constraints of :mod:`knitcap.policy.constraints` applied. Everything is expressed in the
frame of the head model (``frame_id``: the camera or robot frame the ellipsoid was fitted in).

Hand frame: the rotation ``hand2world`` has the columns (o, p, n): the hand's x axis is the
orientation vector o, its y axis the pull vector p, its z axis the normal n = o x p. The quaternion
is that rotation as (x, y, z, w), as ROS writes it, with signs kept continuous along the path.
"left" is the hand on the head's -u side, "right" the one on +u.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.constraints import Constraints, apply_orientation_limits, separate_hands
from knitcap.policy.coordinates import DELTA_DEFAULT, LEFT, RIGHT, position_local
from knitcap.policy.frames import tangent_frames_local
from knitcap.policy.spline import Policy
from knitcap.policy.timing import DEFAULT_DURATION_S

FloatArray = NDArray[np.float64]
TRAJECTORY_SCHEMA = "knitcap.trajectory/1"
SIDES = {"left": LEFT, "right": RIGHT}


def continuous_quaternions(rotations: FloatArray) -> FloatArray:
    """Quaternions (x, y, z, w) of rotation matrices (n, 3, 3), signs flipped for continuity."""
    q = Rotation.from_matrix(rotations).as_quat()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


@dataclass(frozen=True)
class HandPath:
    """One hand along the trajectory: positions and the frame vectors o, p, n (each (n, 3)) and
    the quaternions (n, 4, x y z w), all in the trajectory's frame."""

    position: FloatArray
    o: FloatArray
    p: FloatArray
    n: FloatArray
    quaternion_xyzw: FloatArray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.quaternion_xyzw is None:
            rot = np.stack([self.o, self.p, self.n], axis=-1)
            object.__setattr__(self, "quaternion_xyzw", continuous_quaternions(rot))
        for name in ("position", "o", "p", "n", "quaternion_xyzw"):
            arr = np.asarray(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def rotation(self) -> FloatArray:
        """hand2world rotations (n, 3, 3) with columns o, p, n."""
        return np.stack([self.o, self.p, self.n], axis=-1)


@dataclass(frozen=True)
class DualArmTrajectory:
    """Time stamps, theta, phi and both hands' poses (paper §IV), in frame ``frame_id``."""

    t: FloatArray
    theta: FloatArray
    phi: FloatArray
    left: HandPath
    right: HandPath
    frame_id: str = "world"
    delta: float = DELTA_DEFAULT
    controls: FloatArray | None = None
    constraints: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("t", "theta", "phi"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise KnitcapError(f"trajectory field {name} has shape {arr.shape}, expected ({n},)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if n < 2:
            raise KnitcapError("a trajectory needs at least 2 samples")
        if np.any(np.diff(self.t) <= 0):
            raise KnitcapError("trajectory time stamps must increase strictly")

    @property
    def samples(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def hand(self, side: str) -> HandPath:
        if side not in SIDES:
            raise KnitcapError(f"hand must be 'left' or 'right', got {side!r}")
        return self.left if side == "left" else self.right

    def hand_distance(self) -> FloatArray:
        """Distance between the two hands at each sample (m)."""
        return np.linalg.norm(self.left.position - self.right.position, axis=1)

    def theta_at(self, time: float) -> float:
        """theta at time ``time`` (linear interpolation, clamped to the path)."""
        return float(np.interp(time, self.t, self.theta))

    @classmethod
    def from_policy(
        cls,
        ellipsoid: Ellipsoid,
        policy: Policy,
        duration: float = DEFAULT_DURATION_S,
        samples: int = 100,
        delta: float = DELTA_DEFAULT,
        constraints: Constraints | None = None,
        frame_id: str = "world",
    ) -> DualArmTrajectory:
        """Execute ``policy`` on ``ellipsoid``: ``samples`` poses over ``duration`` seconds."""
        if not (np.isfinite(duration) and duration > 0):
            raise KnitcapError(f"duration must be > 0 s, got {duration}")
        if int(samples) != samples or samples < 2:
            raise KnitcapError(f"samples must be an integer >= 2, got {samples}")
        if not (np.isfinite(delta) and 0 <= delta < 0.2):
            raise KnitcapError(f"Delta must lie in [0, 0.2) m, got {delta}")
        cons = Constraints() if constraints is None else constraints
        theta = np.linspace(0.0, np.pi, int(samples))
        phi = policy.phi(theta)
        t = duration * theta / np.pi
        hands = {}
        for name, side in SIDES.items():
            local = separate_hands(position_local(ellipsoid.semi_axes, theta, phi, delta, side), side, cons)
            o, p, n = apply_orientation_limits(
                *tangent_frames_local(ellipsoid.semi_axes, theta, phi, delta, side), cons, side
            )
            hands[name] = HandPath(
                position=ellipsoid.to_world(local),
                o=ellipsoid.directions_to_world(o),
                p=ellipsoid.directions_to_world(p),
                n=ellipsoid.directions_to_world(n),
            )
        return cls(
            t=t,
            theta=theta,
            phi=phi,
            left=hands["left"],
            right=hands["right"],
            frame_id=frame_id,
            delta=float(delta),
            controls=np.asarray(policy.controls, float),
            constraints=cons.to_dict(),
        )
