"""The demo behind ``make demo``: the pipeline end to end on embedded defaults.

Stage by stage it grows with the project; each stage writes its files into ``out/`` and says so.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from knitcap.head.model import HeadModel, save_head
from knitcap.policy.export import FORMATS, save_trajectory
from knitcap.policy.plot import plot_trajectory
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory

DEMO_SEMI_AXES = (0.075, 0.10, 0.10)  # m: a mannequin-sized head
DEMO_CONTROLS = (0.9, 0.8, 0.7, 0.7, 0.8, 0.9)  # rad


@dataclass
class DemoResult:
    """What the demo wrote and measured."""

    out: Path
    files: dict[str, Path] = field(default_factory=dict)
    numbers: dict[str, float] = field(default_factory=dict)


def run_demo(out: Path, echo: Callable[[str], None] = print) -> DemoResult:
    """Run every demo stage into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    result = DemoResult(out=out)
    head = HeadModel.from_semi_axes(*DEMO_SEMI_AXES, frame_id="world")
    save_head(head, out / "head.json")
    result.files["head"] = out / "head.json"
    policy = Policy(DEMO_CONTROLS)
    start = time.perf_counter()
    traj = DualArmTrajectory.from_policy(
        head.ellipsoid, policy, duration=10.0, samples=100, frame_id=head.frame_id
    )
    result.numbers["trajectory_build_ms"] = (time.perf_counter() - start) * 1e3
    result.numbers["min_hand_distance_m"] = float(traj.hand_distance().min())
    for fmt in FORMATS:
        path = out / f"trajectory.{fmt if fmt != 'ros' else 'ros.json'}"
        save_trajectory(traj, path, fmt)
        result.files[f"trajectory_{fmt}"] = path
    plot_trajectory(
        traj, head.ellipsoid, out / "trajectory.png", title="Default policy on a mannequin-sized head"
    )
    result.files["trajectory_plot"] = out / "trajectory.png"
    echo(
        f"policy space: {traj.samples} poses of both hands in "
        f"{result.numbers['trajectory_build_ms']:.1f} ms, "
        f"hands at least {result.numbers['min_hand_distance_m']:.3f} m apart"
    )
    return result
