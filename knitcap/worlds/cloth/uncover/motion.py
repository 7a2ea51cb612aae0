"""The motion of §VIII in the finger scene: pinch, pull back along a line, release, settle; and the
head's nod after it, which checks that the cap sits firmly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.worlds.cloth.uncover.params import UncoverParams
from knitcap.worlds.cloth.uncover.scene import FingerScene


def smoothstep(x: float) -> float:
    """3 x^2 - 2 x^3 on [0, 1], clamped."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class MotionResult:
    """How far (m) the finger moved while it held the fabric, whether the fabric slipped out of it,
    the finger's peak (filtered) force (N) and the simulated time of the motion (s)."""

    pulled: float
    slipped: bool
    peak_force: float
    sim_time: float


def _settle(scene: FingerScene, duration: float, t: float, phase: str, observer: Any) -> float:
    import mujoco

    m, d = scene.model, scene.data
    ts = float(m.opt.timestep)
    min_steps = round(0.2 / ts)
    rest = scene.sim.params.rest_speed
    for k in range(1, round(duration / ts) + 1):
        mujoco.mj_step(m, d)
        t += ts
        if observer is not None and k % 5 == 0:
            observer(phase, t, m, d)
        if k >= min_steps and k % 10 == 0 and float(np.max(np.abs(d.qvel))) < rest:
            break
    return t


def run_motion(
    scene: FingerScene, params: UncoverParams, pull_frame: Ellipsoid, observer: Any = None
) -> MotionResult:
    """Pinch the scene's vertex, pull it along ``params``' line in ``pull_frame`` (the perceived
    head), release and settle (the nod that follows is :func:`nod`)."""
    import mujoco

    m, d = scene.model, scene.data
    ts = float(m.opt.timestep)
    start = np.array(d.flexvert_xpos[scene.vertex], float)
    direction = params.direction(pull_frame)
    d.mocap_pos[scene.finger] = start
    d.eq_active[scene.eq] = 1
    mujoco.mj_forward(m, d)
    n_hold = round(params.hold_time / ts)
    n_pull = max(1, round(params.length / params.speed / ts))
    alpha = min(1.0, ts / params.force_filter)
    filt = peak = 0.0
    slipped = False
    pulled = 0.0
    t = 0.0
    for k in range(n_hold + n_pull + n_hold):
        s = smoothstep((k + 1 - n_hold) / n_pull)
        d.mocap_pos[scene.finger] = start + direction * params.length * s
        mujoco.mj_step(m, d)
        t += ts
        filt += alpha * (scene.finger_force() - filt)
        peak = max(peak, filt)
        pulled = params.length * s
        if observer is not None and k % 5 == 0:
            observer("uncover", t, m, d)
        if filt > params.slip_force:
            slipped = True
            break
    d.eq_active[scene.eq] = 0
    t = _settle(scene, params.settle_time, t, "uncover_settle", observer)
    if not np.all(np.isfinite(d.qpos)):
        raise KnitcapError("the cloth simulation diverged during the eye-uncovering motion")
    return MotionResult(pulled=pulled, slipped=slipped, peak_force=peak, sim_time=t)


def nod(scene: FingerScene, t: float = 0.0, observer: Any = None) -> float:
    """The world's disturbance in the finger scene (the true head nods: gravity tilted back, then
    forth along v) and the settling after it; returns the simulated time at the end."""
    import mujoco

    sim, m, d = scene.sim, scene.model, scene.data
    p = sim.params
    if p.disturb_time <= 0 or p.disturb_accel <= 0:
        return t
    ts = float(m.opt.timestep)
    g0 = m.opt.gravity.copy()
    v = np.asarray(sim.ellipsoid.v, float)
    half = round(0.5 * p.disturb_time / ts)
    try:
        for sign in (-1.0, 1.0):
            m.opt.gravity[:] = g0 + sign * p.disturb_accel * v
            for i in range(half):
                mujoco.mj_step(m, d)
                if observer is not None and i % 5 == 0:
                    observer("uncover_nod", t + i * ts, m, d)
            t += half * ts
    finally:
        m.opt.gravity[:] = g0
    t = _settle(scene, p.after_time, t, "uncover_after", observer)
    if not np.all(np.isfinite(d.qpos)):
        raise KnitcapError("the cloth simulation diverged during the nod after the eye-uncovering motion")
    return t
