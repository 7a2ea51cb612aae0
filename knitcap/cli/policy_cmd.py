"""``knitcap trajectory``: a head file and control points to the timed poses of both hands (§IV)."""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path

import typer

from knitcap.cli.app import app
from knitcap.cli.options import parse_floats
from knitcap.policy.timing import DEFAULT_DURATION_S

#: Upper bounds of the size options (no typo passes them).
MAX_SAMPLES = 100_000
MAX_DURATION_S = 3600.0
MAX_CONTROLS = 1000


class TrajectoryFormat(StrEnum):
    json = "json"
    csv = "csv"
    npz = "npz"
    ros = "ros"


@app.command("trajectory")
def trajectory_cmd(
    head: Path = typer.Option(..., "--head", help="Head model file (knitcap.head/1 JSON, from fit-head)."),
    controls: str = typer.Option(
        ..., "--controls", help="B-spline control points phi_1..phi_N in rad, e.g. 0.9,0.8,0.7,0.7,0.8,0.9"
    ),
    out: Path = typer.Option(..., "--out", help="Output trajectory file."),
    delta: float = typer.Option(0.01, "--delta", help="Fingertip distance from the ellipsoid, m."),
    samples: int = typer.Option(100, "--samples", help="Number of poses along the path."),
    duration: float = typer.Option(DEFAULT_DURATION_S, "--duration", help="Duration of the path, s."),
    fmt: TrajectoryFormat | None = typer.Option(
        None, "--format", help="json | csv | npz | ros (default: from --out's suffix)."
    ),
    ros_version: int = typer.Option(2, "--ros-version", help="ROS message flavour for --format ros: 1 or 2."),
    plot: Path | None = typer.Option(
        None, "--plot", help="Also draw the path and the hand frames to this PNG."
    ),
    no_constraints: bool = typer.Option(
        False, "--no-constraints", help="Pure eqs. (2)-(4), no safety limits."
    ),
) -> None:
    """Build the timed poses of both hands from a head model and a policy (paper §IV)."""
    from knitcap.checks import check_float, check_int
    from knitcap.cli.common import read_head, status
    from knitcap.errors import KnitcapError
    from knitcap.fileio import FIGURE_FORMATS, check_distinct, output_target
    from knitcap.policy.constraints import Constraints
    from knitcap.policy.export import TRAJECTORY_FORMATS, trajectory_bytes
    from knitcap.policy.spline import Policy
    from knitcap.policy.trajectory import DualArmTrajectory

    samples = check_int("--samples", samples, 2, MAX_SAMPLES)
    duration = check_float("--duration", duration, 0.0, MAX_DURATION_S, low_open=True)
    delta = check_float("--delta", delta, 0.0, 0.2, high_open=True)
    if ros_version not in (1, 2):
        raise KnitcapError(f"--ros-version must be one of 1, 2, got {ros_version}")
    values = parse_floats(controls, "--controls")
    if len(values) > MAX_CONTROLS:
        raise KnitcapError(f"--controls must have at most {MAX_CONTROLS} control points, got {len(values)}")
    inputs = {"--head": head}
    target = output_target(out, formats=TRAJECTORY_FORMATS, fmt=fmt.value if fmt else None, inputs=inputs)
    figure = (
        output_target(plot, formats=FIGURE_FORMATS, inputs=inputs, option="--plot", stdout=False)
        if plot is not None
        else None
    )
    check_distinct(target, figure)
    model = read_head(head, "--head")
    policy = Policy(values)
    start = time.perf_counter()
    traj = DualArmTrajectory.from_policy(
        model.ellipsoid,
        policy,
        duration=duration,
        samples=samples,
        delta=delta,
        constraints=Constraints.none() if no_constraints else Constraints(),
        frame_id=model.frame_id,
    )
    elapsed = time.perf_counter() - start
    data = trajectory_bytes(traj, target.format, ros_version=ros_version)
    if figure is not None:  # the figure first: a failure leaves no trajectory behind either
        from knitcap.policy.plot import plot_trajectory

        with figure.writing() as tmp:
            plot_trajectory(traj, model.ellipsoid, tmp)
    target.write_bytes(data)
    status(
        f"wrote {target.display} ({samples} poses over {duration:g} s, frame {model.frame_id}, min hand "
        f"distance {traj.hand_distance().min():.3f} m, built in {elapsed * 1e3:.1f} ms)"
        + (f"; plot {figure.display}" if figure is not None else ""),
        target,
    )
