"""Building a DualArmTrajectory of 1,000 samples (policy space, paper §IV), constraints on."""

from __future__ import annotations

import statistics
import time

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory


def run() -> dict:
    head = Ellipsoid.from_angles([0.1, 0.6, 0.2], 0.05, 0.0, 0.3, [0.075, 0.10, 0.10])
    policy = Policy([0.9, 0.8, 0.7, 0.7, 0.8, 0.9])
    times = []
    for _ in range(30):
        start = time.perf_counter()
        DualArmTrajectory.from_policy(head, policy, samples=1000)
        times.append(time.perf_counter() - start)
    median_ms = statistics.median(times) * 1e3
    return {
        "samples": 1000,
        "repeats": 30,
        "median_ms": round(median_ms, 3),
        "min_ms": round(min(times) * 1e3, 3),
        "target_ms": 50.0,
        "target_met": median_ms < 50.0,
    }
