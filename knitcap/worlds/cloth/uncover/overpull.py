"""The robot's habit that §VIII reports, "the robot tends to pull the cap too far over the face",
as a continuation of a trajectory."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.trajectory import DualArmTrajectory, HandPath

FloatArray = NDArray[np.float64]


def overpull_trajectory(
    traj: DualArmTrajectory,
    ellipsoid: Ellipsoid,
    depth: float = 0.05,
    duration: float = 0.5,
    samples: int = 25,
) -> DualArmTrajectory:
    """``traj`` continued past its end at the front pole: both hands slide ``depth`` metres further
    down the face (along -w of ``ellipsoid``, the head the trajectory was planned on, keeping their
    clearance from it) in ``duration`` seconds (a cosine profile), before the release. The simulated
    cap does not cover the eyes on its own (the elastic rim climbs above them while it settles);
    this reproduces the robot's over-pull. theta stays pi on the added samples."""
    for name, value in (("depth", depth), ("duration", duration)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise KnitcapError(f"overpull {name} must be > 0, got {value!r}")
    if not isinstance(samples, int) or samples < 1:
        raise KnitcapError(f"overpull samples must be an integer >= 1, got {samples!r}")
    a, b, c = (float(x) for x in ellipsoid.semi_axes)
    if depth >= c:
        raise KnitcapError(f"overpull depth {depth} m must be smaller than the head's c = {c} m")

    def surface_v(u: FloatArray, w: FloatArray) -> FloatArray:
        return b * np.sqrt(np.maximum(0.0, 1.0 - (u / a) ** 2 - (w / c) ** 2))

    k = np.arange(1, samples + 1) / samples
    s = 0.5 - 0.5 * np.cos(np.pi * k)
    hands = {}
    for name in ("left", "right"):
        h = traj.hand(name)
        end = ellipsoid.to_local(h.position[-1:])[0]
        clearance = end[1] - float(surface_v(end[0:1], end[2:3])[0])
        w = end[2] - depth * s
        u = np.full(samples, end[0])
        local = np.stack([u, surface_v(u, w) + clearance, w], axis=1)

        def hold(x: FloatArray) -> FloatArray:
            return np.concatenate([x, np.repeat(x[-1:], samples, axis=0)])

        hands[name] = HandPath(
            position=np.concatenate([h.position, ellipsoid.to_world(local)]),
            o=hold(h.o),
            p=hold(h.p),
            n=hold(h.n),
        )
    return DualArmTrajectory(
        t=np.concatenate([traj.t, traj.t[-1] + duration * k]),
        theta=np.concatenate([traj.theta, np.full(samples, traj.theta[-1])]),
        phi=np.concatenate([traj.phi, np.full(samples, traj.phi[-1])]),
        left=hands["left"],
        right=hands["right"],
        frame_id=traj.frame_id,
        delta=traj.delta,
        controls=traj.controls,
        constraints=dict(traj.constraints),
    )
