"""The eye-uncovering motion of §VIII from a rollout's final state, and a rollout followed by it."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.metrics import cap_measures
from knitcap.worlds.cloth.uncover.eyes import eye_coverage, eye_points
from knitcap.worlds.cloth.uncover.grasp import grasp_point
from knitcap.worlds.cloth.uncover.motion import nod, run_motion
from knitcap.worlds.cloth.uncover.overpull import overpull_trajectory
from knitcap.worlds.cloth.uncover.params import UncoverParams
from knitcap.worlds.cloth.uncover.result import UInt8Array, UncoverResult, not_performed
from knitcap.worlds.cloth.uncover.scene import FingerScene
from knitcap.worlds.cloth.variability import NOMINAL


def _camera(model: Any, ellipsoid: Ellipsoid, fps: float) -> Any:
    """A :class:`~knitcap.worlds.cloth.render.FrameRecorder` looking at the face."""
    from knitcap.worlds.cloth.render import FrameRecorder

    v = np.asarray(ellipsoid.v, float)
    azimuth = math.degrees(math.atan2(-v[1], -v[0]))
    center = np.asarray(ellipsoid.center, float) + 0.01 * np.asarray(ellipsoid.w, float)
    return FrameRecorder(model, center, fps=fps, azimuth=azimuth, elevation=-8.0, distance=0.36)


def uncover_from_state(
    sim: Any,
    params: UncoverParams | None = None,
    *,
    grasp_ellipsoid: Ellipsoid | None = None,
    frames_fps: float = 0.0,
    observer: Any = None,
) -> UncoverResult:
    """The eye-uncovering motion of §VIII from the current state of ``sim`` (a
    :class:`~knitcap.worlds.cloth.sim.ClothSim` after a rollout, its conditions applied; its own
    state is left unchanged: the motion runs in a copy). The grasp point and the pull line are
    found on ``grasp_ellipsoid`` (the perceived head a robot plans on; default the sim's true
    head); the eyes are measured on the true head. ``frames_fps`` > 0 renders frames from the
    front (needs ``MUJOCO_GL=egl``); ``observer(phase, t, model, data)`` sees the variant model."""
    params = UncoverParams() if params is None else params
    frame = sim.ellipsoid if grasp_ellipsoid is None else grasp_ellipsoid
    wall0 = time.perf_counter()
    before = eye_coverage(sim, params)
    m0 = sim.measure()
    grasp = grasp_point(frame, sim.layout.cap, sim.data.flexvert_xpos)
    reason = ""
    if not m0["on_head"]:
        reason = "the cap is not on the head"
    elif grasp is None:
        reason = "no fabric on the symmetry plane at the face side"
    if reason or grasp is None:
        return replace(
            not_performed(reason, before, params.threshold, m0), wall_time=time.perf_counter() - wall0
        )
    marks = None
    if frames_fps > 0:
        marks = sim.ellipsoid.to_world(eye_points(sim.ellipsoid, sim.shape, params.points_per_eye)[0])
    scene = FingerScene(sim, grasp.vertex, marks)
    rec = None
    if frames_fps > 0:
        import mujoco

        for name in ("hand_left", "hand_right"):  # the released hands, out of the picture
            body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, name)
            scene.model.geom_rgba[scene.model.geom_bodyid == body, 3] = 0.0
        rec = _camera(scene.model, sim.ellipsoid, frames_fps)
    frames: tuple[UInt8Array, ...] = ()
    try:
        if rec is not None:
            rec.frame(scene.data)

        def watch(phase: str, t: float, model: Any, data: Any) -> None:
            if rec is not None:
                rec(phase, t, model, data)
            if observer is not None:
                observer(phase, t, model, data)

        watcher = watch if (rec or observer) else None
        motion = run_motion(scene, params, frame, watcher)
        after = eye_coverage(sim, params, data=scene.data)  # what the motion did
        t_end = nod(scene, motion.sim_time, watcher) if params.nod else motion.sim_time
        if rec is not None:
            rec.frame(scene.data)
            frames = tuple(rec.frames)
    finally:
        if rec is not None:
            rec.close()
    after_nod = eye_coverage(sim, params, data=scene.data)
    m1 = cap_measures(sim.ellipsoid, sim.layout.cap, scene.data.flexvert_xpos[: len(sim.layout.cap.points)])
    on_head = bool(m1["on_head"] and m1["crown_coverage"] >= sim.params.on_head_coverage)
    return UncoverResult(
        performed=True,
        reason="",
        covered_before=before,
        covered_after=after,
        covered_after_nod=after_nod,
        eyes_uncovered=after <= params.threshold,
        grasp_point=frame.to_world(grasp.point[None, :])[0],
        grasp_vertex=grasp.vertex,
        pulled=motion.pulled,
        slipped=motion.slipped,
        peak_force=motion.peak_force,
        on_head_after=on_head,
        crown_coverage_after=float(m1["crown_coverage"]),
        sim_time=t_end,
        wall_time=time.perf_counter() - wall0,
        frames=frames,
    )


def uncover_eyes(
    world: Any,
    policy: Policy | Any,
    params: UncoverParams | None = None,
    seed: int | None = None,
    *,
    overpull: float = 0.0,
    frames_fps: float = 0.0,
) -> UncoverResult:
    """Roll out ``policy`` in a :class:`~knitcap.worlds.cloth.world.ClothWorld` (the rollout's seed
    ``seed`` draws its conditions; with ``overpull`` > 0 the hands slide that far further down the
    face before the release, :func:`overpull_trajectory`), then do the eye-uncovering motion of §VIII
    on the cap, grasping on the perceived head's symmetry plane. The result carries the rollout's
    outcome (``result.with_outcome()`` adds the eye measures to its details); after a slip or a fall
    there is no motion (``performed`` False)."""
    params = UncoverParams() if params is None else params
    if not (hasattr(world, "prepare") and hasattr(world, "run") and hasattr(world, "policy_head")):
        raise KnitcapError(f"uncover_eyes needs a ClothWorld, got {type(world).__name__}")
    if getattr(world, "uncover", None) is not None:
        raise KnitcapError("uncover_eyes needs a world without its own uncover step (uncover=None)")
    if isinstance(policy, DualArmTrajectory):
        raise KnitcapError("uncover_eyes takes a policy (its trajectory is planned by the world)")
    if not isinstance(policy, Policy):
        policy = Policy(np.asarray(policy, float))
    sim, traj, cond = world.prepare(policy, seed)
    frame = cond.perceived(world.policy_head.ellipsoid)
    if overpull > 0:
        traj = overpull_trajectory(traj, frame, depth=overpull)
    outcome = world.run(sim, traj, policy.phi_mean(), cond, seed)
    if outcome.details.get("slip"):
        cov = eye_coverage(sim, params)
        off = {"on_head": False, "crown_coverage": 0.0}
        res = not_performed("the rim slipped out of the hands during the path", cov, params.threshold, off)
        return replace(res, outcome=outcome)
    sim.apply(cond)
    try:
        res = uncover_from_state(sim, params, grasp_ellipsoid=frame, frames_fps=frames_fps)
    finally:
        sim.apply(NOMINAL)
    return replace(res, outcome=outcome)
