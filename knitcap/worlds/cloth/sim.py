"""One cloth simulation: the compiled model, its start state (made once by a pre-roll), and the
execution of a :class:`~knitcap.policy.trajectory.DualArmTrajectory`.

Phases of a rollout: ``path`` (the hands follow the trajectory; a slip ends the rollout),
``settle`` (after the release, until the cap is at rest), ``disturb`` (the head nods: gravity tilted
back, then forth along v), ``after`` (until the cap is at rest again). The phases after the release
end early when the cap has fallen below the head.

A rollout's :class:`~knitcap.worlds.cloth.variability.Conditions` (friction of the fabric on the
head, the shell's stiffness, the slip threshold, where each hand grips the rim) are set on the
compiled model before the rollout and reset after it: no recompilation. The cap's size needs
another model (one :class:`ClothSim` per size).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.head import HeadShape
from knitcap.worlds.cloth.metrics import cap_measures
from knitcap.worlds.cloth.model import N_HELPERS, PINCH_LEFT, PINCH_RIGHT, ModelLayout, build_mjcf
from knitcap.worlds.cloth.params import ClothParams
from knitcap.worlds.cloth.variability import NOMINAL, Conditions

FloatArray = NDArray[np.float64]
#: observer(phase, sim_time, mujoco.MjModel, mujoco.MjData), called every few steps (for videos).
Observer = Callable[[str, float, Any, Any], None]

CHECK_EVERY = 10
#: how far (m) a trajectory may start from the start state's hand positions; the hands first
#: move there at most APPROACH_SPEED (m/s), taking at least APPROACH_MIN_TIME (s)
MAX_START_OFFSET = 0.03
APPROACH_SPEED = 0.1
APPROACH_MIN_TIME = 0.1


@dataclass(frozen=True)
class SimResult:
    """What one execution measured. ``slip_theta`` is the polar angle of a slip (None: no slip);
    ``measures`` are those of :func:`~knitcap.worlds.cloth.metrics.cap_measures` after the last
    phase, ``measures_before`` before the disturbance (both None after a slip)."""

    slip_theta: float | None
    peak_force: float
    fell: bool
    measures_before: dict[str, Any] | None
    measures: dict[str, Any] | None
    sim_time: float
    steps: int
    wall_time: float


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class ClothSim:
    """A compiled cloth world for one head and one parameter set, with its start state."""

    def __init__(self, ellipsoid: Ellipsoid, shape: HeadShape, params: ClothParams) -> None:
        import mujoco

        self.ellipsoid = ellipsoid
        self.shape = shape
        self.params = params
        nominal = self.trajectory(Policy(np.full(4, 0.5)))
        hand_start = np.stack([nominal.left.position[0], nominal.right.position[0]])
        self.layout: ModelLayout = build_mjcf(ellipsoid, shape, params, hand_start)
        try:
            self.model = mujoco.MjModel.from_xml_string(self.layout.xml)
        except ValueError as exc:  # MuJoCo's compiler errors
            raise KnitcapError(f"the cloth model does not compile: {str(exc).splitlines()[0]}") from None
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._g0 = m.opt.gravity.copy()
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        head_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "head")
        self._head_geoms = np.flatnonzero(m.geom_bodyid == head_body)
        self._friction0 = (m.geom_friction[self._head_geoms, 0].copy(), float(m.flex_friction[0, 0]))
        self._stiffness0 = (m.flex_stiffness.copy(), m.flex_bending.copy())
        self.start_state = self._preroll()
        self.conditions: Conditions = NOMINAL

    # ------------------------------------------------------------------ set-up
    def trajectory(self, policy: Policy) -> DualArmTrajectory:
        """The world's trajectory of ``policy`` (its duration, samples and Delta)."""
        p = self.params
        return DualArmTrajectory.from_policy(
            self.ellipsoid, policy, duration=p.path_duration, samples=p.trajectory_samples, delta=p.delta
        )

    def _preroll(self, observer: Observer | None = None) -> FloatArray:
        """Move the hands to the path start and hook the back of the rim under the occiput with the
        helper fingers, let go of the helpers, settle; return the state."""
        import mujoco

        m, d, lay = self.model, self.data, self.layout
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        ts = m.opt.timestep
        start = d.mocap_pos.copy()
        goal = start.copy()
        goal[0:2] = lay.hand_start
        goal[2 : 2 + N_HELPERS] = lay.helper_goals
        total = self.params.preroll_time
        move, hold = 0.55 * total, 0.7 * total
        for k in range(round(total / ts)):
            t = (k + 1) * ts
            s = _smoothstep(t / move)
            d.mocap_pos[:] = start + (goal - start) * s
            if t >= hold:
                d.eq_active[2 : 2 + N_HELPERS] = 0
            mujoco.mj_step(m, d)
            if observer is not None and k % 5 == 0:
                observer("preroll", t, m, d)
        if not np.all(np.isfinite(d.qpos)):
            raise KnitcapError("the cloth pre-roll diverged; try a smaller timestep")
        state = np.empty(mujoco.mj_stateSize(m, self._spec))
        mujoco.mj_getState(m, d, state, self._spec)
        return state

    def apply(self, conditions: Conditions) -> None:
        """Set a rollout's physical conditions on the model (friction, stiffness; the slip
        threshold and the grips are read by :meth:`run`). :data:`NOMINAL` restores the model's own."""
        m = self.model
        mu = conditions.head_friction
        m.geom_friction[self._head_geoms, 0] = self._friction0[0] if mu is None else mu
        m.flex_friction[0, 0] = self._friction0[1] if mu is None else mu
        k = conditions.stiffness
        m.flex_stiffness[:] = self._stiffness0[0] if k == 1.0 else self._stiffness0[0] * k
        m.flex_bending[:] = self._stiffness0[1] if k == 1.0 else self._stiffness0[1] * k
        self.conditions = conditions

    def reset(self) -> None:
        """Restore the start state (pinches on at the nominal grip, helpers off, gravity normal)."""
        import mujoco

        m, d = self.model, self.data
        mujoco.mj_setState(m, d, self.start_state, self._spec)
        d.eq_active[:] = 0
        d.eq_active[PINCH_LEFT] = 1
        d.eq_active[PINCH_RIGHT] = 1
        m.eq_data[[PINCH_LEFT, PINCH_RIGHT], 0:3] = 0.0
        d.mocap_quat[:] = (1.0, 0.0, 0.0, 0.0)
        m.opt.gravity[:] = self._g0
        mujoco.mj_forward(m, d)

    def grip_anchors(self, traj: DualArmTrajectory, conditions: Conditions) -> FloatArray | None:
        """Each hand's anchor (2, 3) in its own frame at the path start: where its rim vertex sits
        relative to the fingertip for the conditions' grip offsets (along the rim, in the direction
        of the rim's vertex order; over the thumb, in the cap's surface square to the rim, away from
        the crown). None for the nominal grip."""
        if not any(x for g in conditions.grip_offsets for x in g):
            return None
        cap, x = self.layout.cap, self.data.flexvert_xpos
        rim = list(int(v) for v in cap.rim)
        out = np.zeros((2, 3))
        for h, (vertex, hand) in enumerate(
            zip(self.layout.pinch_vertices, (traj.left, traj.right), strict=True)
        ):
            i = rim.index(vertex)
            n = len(rim)
            t = x[rim[(i + 1) % n]] - x[rim[(i - 1) % n]]
            t /= np.linalg.norm(t)
            e = x[vertex] - x[int(cap.rings[1][i])]  # down the cap's wall, made square to the rim
            e -= (e @ t) * t
            e /= np.linalg.norm(e)
            along, over = conditions.grip_offsets[h]
            out[h] = hand.rotation[0].T @ (-along * t + over * e)
        return out

    # ------------------------------------------------------------------ execution
    def measure(self) -> dict[str, Any]:
        """The cap's measures now; ``on_head`` also asks for ``on_head_coverage`` of the crown."""
        m = cap_measures(self.ellipsoid, self.layout.cap, self.data.flexvert_xpos)
        m["on_head"] = bool(m["on_head"] and m["crown_coverage"] >= self.params.on_head_coverage)
        return m

    def _fallen(self) -> bool:
        crown = self.ellipsoid.to_local(self.data.flexvert_xpos[self.layout.cap.pole])
        rim = self.ellipsoid.to_local(self.data.flexvert_xpos[self.layout.cap.rim]).mean(axis=0)
        return bool(crown[2] < -self.ellipsoid.c or rim[2] < -1.5 * self.ellipsoid.c)

    def _resting(self) -> bool:
        return float(np.max(np.abs(self.data.qvel))) < self.params.rest_speed

    def _free_phase(
        self, phase: str, duration: float, t0: float, observer: Observer | None
    ) -> tuple[float, int, bool]:
        """Step up to ``duration`` s without hands; stop early at rest or when fallen."""
        import mujoco

        m, d = self.model, self.data
        ts = m.opt.timestep
        n = round(duration / ts)
        min_steps = round(0.2 / ts)
        k = 0
        while k < n:
            chunk = min(CHECK_EVERY, n - k)
            if observer is None:
                mujoco.mj_step(m, d, nstep=chunk)  # the same steps, without a Python call each
                k += chunk
            else:
                for _ in range(chunk):
                    mujoco.mj_step(m, d)
                    k += 1
                    if k % 5 == 0:
                        observer(phase, t0 + k * ts, m, d)
            if chunk == CHECK_EVERY:
                if self._fallen():
                    return t0 + k * ts, k, True
                if k >= min_steps and self._resting():
                    break
        return t0 + k * ts, k, False

    def run(self, traj: DualArmTrajectory, observer: Observer | None = None) -> SimResult:
        """Execute ``traj`` from the start state (see the module docstring for the phases)."""
        import mujoco

        wall0 = time.perf_counter()
        p, m, d = self.params, self.model, self.data
        start = np.stack([traj.left.position[0], traj.right.position[0]])
        offset = float(np.max(np.linalg.norm(start - self.layout.hand_start, axis=1)))
        if offset > MAX_START_OFFSET:
            raise KnitcapError(
                f"the trajectory starts {offset * 100:.1f} cm from where this world's hands hold the cap "
                f"(at most {MAX_START_OFFSET * 100:.0f} cm; was it made for another head?)"
            )
        self.reset()
        anchors = self.grip_anchors(traj, self.conditions)
        ts = m.opt.timestep
        n = max(1, round(traj.duration / ts))
        times = traj.t[0] + traj.duration * np.arange(1, n + 1) / n
        left = np.stack([np.interp(times, traj.t, traj.left.position[:, i]) for i in range(3)], axis=1)
        right = np.stack([np.interp(times, traj.t, traj.right.position[:, i]) for i in range(3)], axis=1)
        theta = np.interp(times, traj.t, traj.theta)
        clock = times - traj.t[0]
        quats = None
        ramp = np.ones(n)
        if anchors is not None:  # the hands turn along the path (the anchors turn with them)
            from scipy.spatial.transform import Rotation, Slerp

            sl = Slerp(traj.t, Rotation.from_quat(traj.left.quaternion_xyzw))
            sr = Slerp(traj.t, Rotation.from_quat(traj.right.quaternion_xyzw))
            quats = np.stack([sl(times).as_quat(scalar_first=True), sr(times).as_quat(scalar_first=True)], 1)
        if offset > 1e-9 or anchors is not None:
            # The hands first move to the path start (a trajectory planned on a perceived head starts
            # a few millimetres from the start state's hold), smoothly, at most APPROACH_SPEED.
            # The grips shift to their offsets meanwhile.
            n_a = max(1, round(max(APPROACH_MIN_TIME, offset / APPROACH_SPEED) / ts))
            u = np.arange(1, n_a + 1) / n_a
            ease = (u * u * (3.0 - 2.0 * u))[:, None]
            ramp = np.concatenate([ease[:, 0], ramp])
            if quats is not None:
                quats = np.concatenate([np.repeat(quats[:1], n_a, axis=0), quats])
            left = np.vstack(
                [self.layout.hand_start[0] + ease * (start[0] - self.layout.hand_start[0]), left]
            )
            right = np.vstack(
                [self.layout.hand_start[1] + ease * (start[1] - self.layout.hand_start[1]), right]
            )
            theta = np.concatenate([np.full(n_a, traj.theta[0]), theta])
            clock = np.concatenate([(np.arange(1, n_a + 1) - n_a) * ts, clock])
            n += n_a
        alpha = min(1.0, ts / p.force_filter)
        slip_force = p.slip_force * self.conditions.slip_factor
        filt_l = filt_r = peak = 0.0
        slip: float | None = None
        steps = 0
        for k in range(n):
            d.mocap_pos[0] = left[k]
            d.mocap_pos[1] = right[k]
            if quats is not None and anchors is not None:
                d.mocap_quat[0:2] = quats[k]
                if ramp[k] < 1.0 or k == 0 or ramp[k - 1] < 1.0:
                    m.eq_data[PINCH_LEFT, 0:3] = ramp[k] * anchors[0]
                    m.eq_data[PINCH_RIGHT, 0:3] = ramp[k] * anchors[1]
            mujoco.mj_step(m, d)
            steps += 1
            # Equality rows come first in the constraint list: 3 for each active connect.
            force = d.efc_force
            fl = math.sqrt(force[0] ** 2 + force[1] ** 2 + force[2] ** 2)
            fr = math.sqrt(force[3] ** 2 + force[4] ** 2 + force[5] ** 2)
            filt_l += alpha * (fl - filt_l)
            filt_r += alpha * (fr - filt_r)
            peak = max(peak, filt_l, filt_r)
            if observer is not None and k % 5 == 0:
                observer("path", clock[k], m, d)
            if max(filt_l, filt_r) > slip_force:
                slip = float(theta[k])
                break
        t_sim = steps * ts
        if not np.all(np.isfinite(d.qpos)):
            raise KnitcapError("the cloth simulation diverged; try a smaller timestep")
        if slip is not None:
            return SimResult(slip, peak, False, None, None, t_sim, steps, time.perf_counter() - wall0)
        d.eq_active[PINCH_LEFT] = 0
        d.eq_active[PINCH_RIGHT] = 0
        t_sim, k, fell = self._free_phase("settle", p.settle_time, t_sim, observer)
        steps += k
        before = self.measure()
        after = before
        if not fell and before["on_head"] and p.disturb_time > 0 and p.disturb_accel > 0:
            v = self.ellipsoid.v
            half = round(0.5 * p.disturb_time / ts)
            for sign in (-1.0, 1.0):
                m.opt.gravity[:] = self._g0 + sign * p.disturb_accel * v
                if observer is None:
                    mujoco.mj_step(m, d, nstep=half)
                for i in range(half if observer is not None else 0):
                    mujoco.mj_step(m, d)
                    if i % 5 == 0:
                        observer("disturb", t_sim + i * ts, m, d)
                t_sim += half * ts
                steps += half
            m.opt.gravity[:] = self._g0
            t_sim, k, fell = self._free_phase("after", p.after_time, t_sim, observer)
            steps += k
            after = self.measure()
        if not np.all(np.isfinite(d.qpos)):
            raise KnitcapError("the cloth simulation diverged; try a smaller timestep")
        return SimResult(None, peak, fell, before, after, t_sim, steps, time.perf_counter() - wall0)
