"""The console's live figures, drawn on the server with matplotlib as SVG.

* ``reward``: the average reward -f of the real rollouts per generation, with its spread, as the
  paper's Fig. 10;
* ``paths``: the (theta, phi) plane: the current rollout's path, the best labelled rollout's path,
  the optimizer's mean, and the labelled paths of the session (green: successful or perfect,
  red: failed, with a cross at theta_fail), as Fig. 9;
* ``head``: the upper half of the head ellipsoid in 3-D (eq. 2 with Delta = 0, both sides) with
  both hands' paths of the current and of the mean policy (eq. 2, with the safety constraints), in
  the head model's frame.

Only matplotlib's object API is used (no pyplot), so drawing is safe in the server's threads.
"""

from __future__ import annotations

import io
import math
import threading
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError

FIGURES = ("reward", "paths", "head")
_LOCK = threading.Lock()
_COLORS = {"failed": "#c0392b", "successful": "#27ae60", "perfect": "#1e8449"}


def _figure(width: float, height: float, projection: str | None = None) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    ax = fig.add_subplot(111, projection=projection) if projection else fig.add_subplot(111)
    return fig, ax


def _svg(fig: Any) -> bytes:
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    FigureCanvasSVG(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def _message(text: str) -> bytes:
    fig, ax = _figure(5.0, 3.2)
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=11, color="#555")
    return _svg(fig)


def rewards_by_generation(rollouts: list[Any]) -> tuple[list[int], list[float], list[float], list[int]]:
    """(generation, mean -f, standard deviation of -f, count) over the labelled rollouts."""
    by_gen: dict[int, list[float]] = {}
    for r in rollouts:
        if r.status == "done" and r.f is not None:
            by_gen.setdefault(int(r.gen), []).append(-float(r.f))
    gens = sorted(by_gen)
    return (
        gens,
        [float(np.mean(by_gen[g])) for g in gens],
        [float(np.std(by_gen[g])) for g in gens],
        [len(by_gen[g]) for g in gens],
    )


def reward_figure(data: dict[str, Any]) -> bytes:
    """Fig. 10: average reward (-f) per generation."""
    gens, means, sds, counts = rewards_by_generation(data["rollouts"])
    if not gens:
        return _message("no labelled rollout yet:\nthe reward per generation appears here")
    fig, ax = _figure(5.0, 3.2)
    ax.errorbar(gens, means, yerr=sds, fmt="o-", color="#2c3e50", ecolor="#95a5a6", capsize=3)
    lam = data["lam"]
    for g, m, c in zip(gens, means, counts, strict=True):
        if c < lam:
            ax.annotate(
                f"{c}/{lam}", (g, m), textcoords="offset points", xytext=(4, 6), fontsize=7, color="#777"
            )
    ax.set_xlabel("generation")
    ax.set_ylabel("average reward  -f")
    ax.set_title(f"session {data['session']}: reward per generation (λ = {lam})", fontsize=10)
    ax.set_xticks(gens)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _svg(fig)


def paths_figure(data: dict[str, Any]) -> bytes:
    """The (theta, phi) plane: the session's labelled paths, the current, best and mean paths."""
    from knitcap.policy.spline import Policy

    fig, ax = _figure(5.0, 3.2)
    theta = np.linspace(0.0, math.pi, 200)
    done = [r for r in data["rollouts"] if r.status == "done"][-60:]
    for r in done:
        color = _COLORS.get(r.outcome or "failed", "#999")
        phi = Policy(np.asarray(r.controls)).phi(theta)
        ax.plot(theta, phi, color=color, alpha=0.25, lw=0.8)
        if r.outcome == "failed" and r.theta_fail is not None and r.theta_fail < math.pi - 1e-9:
            ax.plot(
                [r.theta_fail],
                [float(Policy(np.asarray(r.controls)).phi(r.theta_fail))],
                "x",
                color=color,
                ms=4,
                alpha=0.6,
            )
    if data.get("mean") is not None:
        ax.plot(
            theta, Policy(np.asarray(data["mean"])).phi(theta), "--", color="#2c3e50", lw=1.5, label="mean"
        )
    if data.get("best") is not None:
        ax.plot(theta, Policy(np.asarray(data["best"])).phi(theta), color="#8e44ad", lw=2.0, label="best")
    if data.get("current") is not None:
        cur = Policy(np.asarray(data["current"]))
        ax.plot(theta, cur.phi(theta), color="#e67e22", lw=2.2, label="current")
        th = data.get("current_theta")
        if th is not None:
            ax.plot([th], [float(cur.phi(th))], "o", color="#e67e22", ms=7)
    ax.set_xlim(0, math.pi)
    ax.set_ylim(0, math.pi / 2)
    ax.set_xlabel("θ (rad): back pole → front pole")
    ax.set_ylabel("φ (rad)")
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _svg(fig)


def head_figure(data: dict[str, Any]) -> bytes:
    """The head ellipsoid (upper half) in 3-D with both hands' paths (current and mean policy)."""
    from knitcap.policy.coordinates import LEFT, RIGHT, hand_position
    from knitcap.policy.spline import Policy
    from knitcap.policy.trajectory import DualArmTrajectory

    head = data.get("head")
    if head is None:
        return _message("no head model")
    e = head.ellipsoid
    fig, ax = _figure(4.2, 3.6, projection="3d")
    # the upper half of the head: the policy space (theta, phi) on both sides, eq. (2) with Delta = 0
    th, ph = np.meshgrid(np.linspace(0, math.pi, 25), np.linspace(0, math.pi / 2, 13))
    halves = [hand_position(e, th, ph, delta=0.0, side=side) for side in (LEFT, RIGHT)]
    for world in halves:
        ax.plot_wireframe(
            world[..., 0], world[..., 1], world[..., 2], color="#bbb", lw=0.4, rstride=2, cstride=2
        )
    styles = (("current", "#e67e22", "-"), ("mean", "#2c3e50", "--"))
    for key, color, ls in styles:
        controls = data.get(key)
        if controls is None:
            continue
        traj = DualArmTrajectory.from_policy(
            e, Policy(np.asarray(controls)), duration=data["duration"], samples=60, frame_id=head.frame_id
        )
        for side in ("left", "right"):
            p = traj.hand(side).position
            ax.plot(p[:, 0], p[:, 1], p[:, 2], ls, color=color, lw=1.8, label=key if side == "left" else None)
            ax.scatter([p[0, 0]], [p[0, 1]], [p[0, 2]], color=color, s=10)
    pts = np.concatenate([w.reshape(-1, 3) for w in halves])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, span = (lo + hi) / 2, float(np.max(hi - lo)) * 0.65
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=25, azim=-60)
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"head ({head.frame_id} frame) and hand paths", fontsize=9)
    return _svg(fig)


def render(name: str, data: dict[str, Any]) -> bytes:
    """The SVG bytes of figure ``name`` (one of :data:`FIGURES`) for a console's figure data."""
    if name not in FIGURES:
        raise KnitcapError(f"unknown figure {name!r}; choose one of {', '.join(FIGURES)}")
    if data.get("session") is None:
        return _message("no session open")
    with _LOCK:
        if name == "reward":
            return reward_figure(data)
        if name == "paths":
            return paths_figure(data)
        return head_figure(data)
