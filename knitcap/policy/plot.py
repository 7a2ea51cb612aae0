"""Figures of a trajectory: the path in the (theta, phi) plane beside a 3-D view of the ellipsoid
with both hands' frames (o red, p green, n blue) drawn along the path."""

from __future__ import annotations

import os

import numpy as np

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.trajectory import DualArmTrajectory


def draw_ellipsoid(ax, ellipsoid: Ellipsoid, color: str = "0.6", alpha: float = 0.25, n: int = 24) -> None:
    """A wireframe of ``ellipsoid`` and its axes (u red, v green, w blue) on a 3-D matplotlib axis."""
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n))
    pts = ellipsoid.surface_points(th, ph)
    ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], color=color, alpha=alpha, linewidth=0.5)
    for axis, col, length in zip(ellipsoid.head2world.T, "rgb", ellipsoid.semi_axes, strict=True):
        end = ellipsoid.center + axis * length
        ax.plot(*np.stack([ellipsoid.center, end]).T, color=col, linewidth=2)


def set_equal_3d(ax, points: np.ndarray) -> None:
    """Equal scaling on a 3-D axis around ``points`` (n, 3)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    mid, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)


def plot_trajectory(
    traj: DualArmTrajectory,
    ellipsoid: Ellipsoid,
    path: str | os.PathLike[str],
    frames: int = 12,
    title: str | None = None,
) -> None:
    """Write the two-panel figure to ``path`` (PNG, SVG or PDF by suffix)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5.2))
    ax1 = fig.add_subplot(1, 2, 1)
    ax1.plot(traj.theta, traj.phi, color="tab:blue", linewidth=2, label="phi = B(theta)")
    if traj.controls is not None and len(traj.controls) >= 4:
        from knitcap.policy.spline import Policy

        knots_x = Policy(traj.controls).greville()
        ax1.plot(
            knots_x, traj.controls, "o--", color="0.5", markersize=4, linewidth=0.8, label="control points"
        )
    ax1.set(
        xlim=(0, np.pi),
        ylim=(0, np.pi / 2),
        xlabel="theta (rad): back pole -> front pole",
        ylabel="phi (rad): ear level -> top",
        title="Path in the head-centric policy space",
    )
    ax1.legend(loc="lower center")
    ax1.grid(alpha=0.3)

    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    ax2.view_init(elev=22, azim=-135)
    draw_ellipsoid(ax2, ellipsoid)
    idx = np.linspace(0, traj.samples - 1, frames).round().astype(int)
    scale = 0.35 * float(np.min(ellipsoid.semi_axes))
    for name, col in (("left", "tab:orange"), ("right", "tab:purple")):
        hand = traj.hand(name)
        ax2.plot(*hand.position.T, color=col, linewidth=2, label=f"{name} hand")
        for vec, vcol in ((hand.o, "r"), (hand.p, "g"), (hand.n, "b")):
            ax2.quiver(*hand.position[idx].T, *(vec[idx] * scale).T, color=vcol, linewidth=0.8)
    pts = np.vstack(
        [
            traj.left.position,
            traj.right.position,
            ellipsoid.center + ellipsoid.head2world * ellipsoid.semi_axes,
            ellipsoid.center - ellipsoid.head2world * ellipsoid.semi_axes,
        ]
    )
    set_equal_3d(ax2, pts)
    ax2.set(
        xlabel="x (m)",
        ylabel="y (m)",
        zlabel="z (m)",
        title=f"Hand frames (o red, p green, n blue), {traj.frame_id}",
    )
    ax2.legend(loc="upper left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_constraints(
    path: str | os.PathLike[str],
    controls: tuple[float, ...] = (1.45, 1.2, 0.15, 0.3, 1.2, 1.45),
    semi_axes: tuple[float, float, float] = (0.075, 0.10, 0.10),
) -> None:
    """The figure of ``docs/constraints.md``: for one demanding policy (high at both poles, low at the
    ears), each constrained quantity along theta with and without the limits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.policy.constraints import Constraints, forearm_half_angle
    from knitcap.policy.spline import Policy

    head = Ellipsoid.from_angles([0, 0, 0], 0, 0, 0, semi_axes)
    cons = Constraints()
    policy = Policy(controls)
    raw = DualArmTrajectory.from_policy(head, policy, samples=721, constraints=Constraints.none())
    lim = DualArmTrajectory.from_policy(head, policy, samples=721, constraints=cons)
    deg = np.degrees
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = [
        (
            "pull-vector elevation (deg)",
            lambda tr: deg(np.arcsin(np.clip(tr.right.p[:, 2], -1, 1))),
            [(deg(cons.max_pull_up), "max_pull_up"), (-deg(cons.max_pull_down), "-max_pull_down")],
        ),
        (
            "horizontal forearm angle (deg)",
            lambda tr: deg(2 * forearm_half_angle(tr.right.p)),
            [(deg(cons.max_forearm_angle), "max_forearm_angle")],
        ),
        ("hand distance (m)", lambda tr: tr.hand_distance(), [(cons.min_hand_distance, "min_hand_distance")]),
        (
            "angle of o from the tangent-frame o (deg)",
            lambda tr: deg(np.arccos(np.clip(np.sum(tr.right.o * raw.right.o, axis=1), -1, 1))),
            [],
        ),
    ]
    for ax, (label, fn, limits) in zip(axes.flat, panels, strict=True):
        ax.plot(raw.theta, fn(raw), color="0.6", linestyle="--", label="eqs. (2)-(4) alone")
        ax.plot(lim.theta, fn(lim), color="tab:blue", label="with the constraints")
        for value, name in limits:
            ax.axhline(value, color="tab:red", linewidth=0.8)
            ax.annotate(name, (0.05, value), color="tab:red", fontsize=8, va="bottom")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("theta (rad): back pole -> front pole")
    axes[0, 0].legend(loc="lower left", fontsize=8)
    fig.suptitle(
        f"Safety constraints along phi = B(theta), controls {list(controls)}, head {semi_axes} m (right hand)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
