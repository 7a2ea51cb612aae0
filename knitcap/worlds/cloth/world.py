"""The cloth world: a knit cap pulled onto a head by two pinching hands, simulated in MuJoCo.

### Description

The paper's task (§IV, §VII-C) as a physics simulation the paper did not have. A static head
(by default the analytic head: an ellipsoid with a = 0.08 (ear to ear), b = 0.10 (back to face),
c = 0.11 m (up) on a neck cylinder and a base; or a HeadModel's ellipsoid; or the procedural
mannequin's mesh as convex slabs) and a knit cap: an elastic 2-D MuJoCo flex shell, an open cylinder
with a hemispherical crown whose rim (45 cm around by default) is smaller than the head's girth, so
it must stretch. Two hands, mocap bodies tied to the rim by ``connect`` equalities, follow the
policy's :class:`~knitcap.policy.trajectory.DualArmTrajectory` (eq. 2: "left" on the -u side), from
the back pole to the front pole over ``path_duration`` seconds, planned on the *policy head* (the
perceived head, by default the true one). The start state (made once per model: the hands at the
path start, the back of the rim hooked under the occiput by three helper fingers that then let go)
is restored before every rollout.

### Outcome

* **failed at theta** (slip): the pinch force of either hand, low-passed over ``force_filter``,
  exceeds the slip threshold (``slip_force``, 5 N at the nominal fingertip friction): the rim slips
  out of the hand, the rollout stops, theta_fail is the polar angle reached. Low paths drag the rim
  along the head and slip early.
* **failed at pi** (release): after the path both hands let go; the cap settles; then the head nods
  (gravity tilted by ``disturb_accel`` m/s^2 back, then forth, for ``disturb_time`` s) and the cap
  settles again. The rollout fails if the cap is then not on the head: its rim's centroid must lie
  inside the head ellipsoid (the opening encircles the head), its crown pole above the equator, and
  the cap must cover at least ``on_head_coverage`` (80 %) of the crown (w > c / 2). High paths never
  pull the rim down over the head and the cap slides off.
* **successful**: the cap is on the head after the disturbance.
* **perfect**: successful and the rim sits evenly and deep, no part of the edge folded in: rim
  spread (RMS distance of the rim from its plane) <= ``perfect_rim_spread``, crown coverage >=
  ``perfect_coverage``, no folded rim column, and the rim centroid at most ``perfect_rim_height``
  times c above the centre (the cap pulled down firmly).

``Outcome.details`` holds the measures (``peak_pinch_force``, ``slip``, ``on_head``, ``rim_spread``,
``crown_coverage``, ``folded``, ``rim_height``, ``sim_time``, ``steps``, ...), the rollout's ``seed``
and its drawn ``conditions``, all at full precision.

### Randomness

By default every rollout draws what varies on a real robot from its seed
(:class:`~knitcap.worlds.cloth.variability.Variability`: the cap's placement in the hands, the
friction of the fabric on the head and on the fingertips, the cap's size and stiffness, the
perceived head from the measured error of the §III pipeline); the same seed gives the same
conditions and the same outcome in any process. ``seed=None`` and ``variability="none"`` (the
``--deterministic`` mode) run the nominal world, bit-for-bit repeatable.

### Parameters

``make_world("cloth", **params)`` / :meth:`ClothWorld.from_params`: ``head`` and ``policy_head``
(a knitcap.head/1 file, its JSON object or a HeadModel; default: the analytic head, and the policy
head the physics head), ``variability`` ("default", "none", or an object of ranges), ``shape``
("auto", "ellipsoid", "mannequin"), ``workers`` (processes of :meth:`rollout_batch`), ``uncover``
(the eye-uncovering motion of §VIII after each successful rollout: an object of
:class:`~knitcap.worlds.cloth.uncover.params.UncoverParams` fields) and every
:class:`~knitcap.worlds.cloth.params.ClothParams` field (timestep, cap geometry, thresholds, ...).

### Gymnasium

``knitcap/Cloth-v0`` (:class:`~knitcap.worlds.cloth.env.ClothEnv`): one-step episodes, the action
is the control-point vector, the reward -f (eqs. 5, 6), ``info`` holds the outcome and the seed.

The world keeps the protocols of :mod:`knitcap.worlds.base`: ``World.rollout``,
``BatchWorld.rollout_batch`` and ``Describable.describe``.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.head.model import HeadModel
from knitcap.outcome import Outcome
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.heads import (
    DEFAULT_CENTER,
    DEFAULT_SEMI_AXES,
    SHAPES,
    check_head,
    default_head,
    ellipse_perimeter,
    head_param,
    head_shape,
    scaled_head,
)
from knitcap.worlds.cloth.params import ClothParams
from knitcap.worlds.cloth.variability import NOMINAL, Conditions, Variability

__all__ = [
    "DEFAULT_CENTER",
    "DEFAULT_SEMI_AXES",
    "SHAPES",
    "ClothWorld",
    "default_head",
    "ellipse_perimeter",
    "head_shape",
    "scaled_head",
]


class ClothWorld:
    """The knit cap in a MuJoCo cloth simulation; see the module docstring for the contract."""

    name = "cloth"

    def __init__(
        self,
        head: HeadModel | None = None,
        params: ClothParams | None = None,
        *,
        shape: str = "auto",
        workers: int = 0,
        uncover: Any = None,
        policy_head: HeadModel | None = None,
        variability: Variability | None = None,
    ) -> None:
        self.head = default_head() if head is None else head
        #: the head model whose ellipsoid defines the policy space (eq. 2); by default the physics
        #: head's own. A robot uses its *perceived* head (knitcap fit-head) while the physics stays
        #: the true head: give that model here and perception errors count, as on the robot.
        self.policy_head = self.head if policy_head is None else policy_head
        self.params = ClothParams() if params is None else params
        self.variability = Variability() if variability is None else variability
        self.shape_kind = shape
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 0:
            raise KnitcapError(f"workers must be an integer >= 0, got {workers!r}")
        self.workers = workers
        if isinstance(uncover, dict):
            from knitcap.worlds.cloth.uncover.params import UncoverParams

            uncover = UncoverParams().with_changes(**uncover)
        #: the eye-uncovering motion of §VIII after every successful rollout (None: none)
        self.uncover = uncover
        check_head(self.head, self.params)
        if self.variability.cap_size is not None:
            for s in self.variability.cap_size:
                check_head(self.head, self._scaled_params(s))
        self.shape = head_shape(self.head, shape, self.params.neck_radius)
        self._sims: dict[float, Any] = {}
        self._pool: ProcessPoolExecutor | None = None

    @classmethod
    def from_params(
        cls,
        *,
        head: HeadModel | dict[str, Any] | str | os.PathLike[str] | None = None,
        policy_head: HeadModel | dict[str, Any] | str | os.PathLike[str] | None = None,
        variability: Any = None,
        shape: str = "auto",
        workers: int | None = None,
        uncover: Any = None,
        **params: Any,
    ) -> ClothWorld:
        """The world with these parameters (module docstring, *Parameters*); ``workers`` defaults
        to up to 2, one a core. MuJoCo is imported here, so that a missing ``knitcap[cloth]`` extra
        is reported when the world is made, not at its first rollout."""
        import mujoco  # noqa: F401

        if "randomization" in params:
            raise KnitcapError(
                "the cloth world's 'randomization' is now 'variability' (ranges with their sources, on "
                "by default; 'none' for the deterministic world)"
            )
        return cls(
            head_param(head, "head"),
            ClothParams().with_changes(**params),
            shape=shape,
            workers=int(min(2, os.cpu_count() or 1) if workers is None else workers),
            uncover=uncover,
            policy_head=head_param(policy_head, "policy_head"),
            variability=Variability.from_value(variability),
        )

    def describe(self) -> dict[str, Any]:
        """What defines this world (stored with a learning session)."""
        return {
            "world": self.name,
            "head": self.head.to_dict(),
            "policy_head": None if self.policy_head is self.head else self.policy_head.to_dict(),
            "shape": self.shape.to_dict(),
            "params": self.params.to_dict(),
            "variability": self.variability.to_dict(),
        }

    # ------------------------------------------------------------------ the simulations
    def _scaled_params(self, scale: float) -> ClothParams:
        if scale == 1.0:
            return self.params
        p = self.params
        return p.with_changes(cap_rim_radius=p.cap_rim_radius * scale, cap_length=p.cap_length * scale)

    def sim_for(self, cap_scale: float = 1.0) -> Any:
        """The :class:`~knitcap.worlds.cloth.sim.ClothSim` of a cap ``cap_scale`` times the nominal
        size (built once, then kept)."""
        sim = self._sims.get(cap_scale)
        if sim is None:
            from knitcap.worlds.cloth.sim import ClothSim

            params = self._scaled_params(cap_scale)
            check_head(self.head, params)
            sim = ClothSim(self.head.ellipsoid, self.shape, params)
            self._sims[cap_scale] = sim
        return sim

    @property
    def sim(self) -> Any:
        """The simulation of the nominal cap."""
        return self.sim_for(1.0)

    def conditions(self, seed: int | None) -> Conditions:
        """The conditions of the rollout with ``seed`` (module docstring, *Randomness*)."""
        return self.variability.draw(seed, self.params.cap_rim_radius)

    def trajectory(self, policy: Policy, conditions: Conditions = NOMINAL) -> DualArmTrajectory:
        """The trajectory this world executes for ``policy``: on the policy head as perceived under
        ``conditions``, with the world's duration, samples and Delta."""
        p = self.params
        return DualArmTrajectory.from_policy(
            conditions.perceived(self.policy_head.ellipsoid),
            policy,
            duration=p.path_duration,
            samples=p.trajectory_samples,
            delta=p.delta,
        )

    def prepare(self, policy: Policy | Any, seed: int | None) -> tuple[Any, DualArmTrajectory, Conditions]:
        """The simulation, the trajectory and the conditions of one rollout of ``policy``, with the
        conditions set on the simulation (for callers that watch or extend a rollout)."""
        if not isinstance(policy, Policy):
            policy = Policy(np.asarray(policy, float))
        cond = self.conditions(seed)
        sim = self.sim_for(cond.cap_scale)
        sim.apply(cond)
        return sim, self.trajectory(policy, cond), cond

    def rollout(self, policy: Policy, *, seed: int | None = None) -> Outcome:
        """Execute ``policy`` once; see the module docstring for the outcome."""
        if not isinstance(policy, Policy):
            policy = Policy(np.asarray(policy, float))
        sim, traj, cond = self.prepare(policy, seed)
        return self.run(sim, traj, policy.phi_mean(), cond, seed)

    def rollout_trajectory(self, traj: DualArmTrajectory, seed: int | None = None) -> Outcome:
        """Execute a ready-made trajectory (it must start near this head's back pole); the
        conditions of ``seed`` apply except the perceived head (the trajectory is given)."""
        cond = self.conditions(seed)
        sim = self.sim_for(cond.cap_scale)
        sim.apply(cond)
        return self.run(sim, traj, float(np.mean(traj.phi)), cond, seed)

    def run(
        self,
        sim: Any,
        traj: DualArmTrajectory,
        phi_mean: float,
        conditions: Conditions = NOMINAL,
        seed: int | None = None,
        observer: Any = None,
    ) -> Outcome:
        """Execute ``traj`` in ``sim`` (its conditions applied) and judge it (module docstring)."""
        p = sim.params
        if sim.conditions is not conditions:
            sim.apply(conditions)
        try:
            res = sim.run(traj, observer=observer)
        finally:
            sim.apply(NOMINAL)
        details: dict[str, Any] = {
            "peak_pinch_force": res.peak_force,
            "slip": res.slip_theta is not None,
            "sim_time": res.sim_time,
            "wall_time": res.wall_time,
            "steps": res.steps,
            "head": self.shape.kind,
            "seed": seed,
            "conditions": conditions.to_dict(),
        }
        if res.slip_theta is not None:
            return Outcome("failed", phi_mean, min(res.slip_theta, math.pi), details)
        m = res.measures
        c = float(sim.ellipsoid.c)
        details.update(
            on_head_before_disturbance=bool(res.measures_before["on_head"]),
            on_head=bool(m["on_head"]),
            fell=res.fell,
            rim_spread=float(m["rim_spread"]),
            crown_coverage=float(m["crown_coverage"]),
            folded=float(m["folded"]),
            rim_height=float(m["rim_height_mean"]) / c,
        )
        if not m["on_head"] or res.fell:
            return Outcome("failed", phi_mean, math.pi, details)
        perfect = (
            m["rim_spread"] <= p.perfect_rim_spread
            and m["crown_coverage"] >= p.perfect_coverage
            and m["folded"] == 0.0
            and m["rim_height_mean"] <= p.perfect_rim_height * c
        )
        if self.uncover is not None:
            from knitcap.worlds.cloth.uncover.run import uncover_from_state

            sim.apply(conditions)
            try:
                res_u = uncover_from_state(
                    sim, self.uncover, grasp_ellipsoid=traj_ellipsoid(self, conditions)
                )
            finally:
                sim.apply(NOMINAL)
            details.update(res_u.details())
        return Outcome("perfect" if perfect else "successful", phi_mean, None, details)

    # ------------------------------------------------------------------ batches
    def spec(self) -> dict[str, Any]:
        """What a worker process needs to rebuild this world."""
        from dataclasses import asdict

        return {
            "head": self.head.to_dict(),
            "params": self.params.to_dict(),
            "shape": self.shape_kind,
            "uncover": None if self.uncover is None else asdict(self.uncover),
            "policy_head": None if self.policy_head is self.head else self.policy_head.to_dict(),
            "variability": self.variability.to_dict(),
        }

    def rollout_batch(self, policies: list[Policy], seeds: list[int | None] | None = None) -> list[Outcome]:
        """Roll out a generation: in ``workers`` processes (each builds its models once) when
        workers > 1, else here, one after the other. Same order and outcomes as ``rollout``."""
        seeds = [None] * len(policies) if seeds is None else list(seeds)
        if len(seeds) != len(policies):
            raise KnitcapError(f"{len(policies)} policies but {len(seeds)} seeds")
        controls = [np.asarray(p.controls if isinstance(p, Policy) else p, float).tolist() for p in policies]
        if self.workers <= 1 or len(policies) <= 1:
            return [self.rollout(Policy(np.asarray(c)), seed=s) for c, s in zip(controls, seeds, strict=True)]
        if self._pool is None:
            import multiprocessing

            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
                initargs=(self.spec(),),
            )
        results = list(self._pool.map(_worker_rollout, controls, seeds))
        return [Outcome.from_dict(r) for r in results]

    def close(self) -> None:
        """Stop the worker processes, if any."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> ClothWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)


def traj_ellipsoid(world: ClothWorld, conditions: Conditions) -> Any:
    """The ellipsoid the rollout's trajectory was planned on (the perceived policy head)."""
    return conditions.perceived(world.policy_head.ellipsoid)


def world_from_spec(spec: dict[str, Any]) -> ClothWorld:
    """The world of :meth:`ClothWorld.spec` (in a worker process)."""
    policy_head = spec.get("policy_head")
    return ClothWorld(
        HeadModel.from_dict(spec["head"]),
        ClothParams.from_dict(spec["params"]),
        shape=spec["shape"],
        uncover=spec.get("uncover"),
        policy_head=None if policy_head is None else HeadModel.from_dict(policy_head),
        variability=Variability.from_value(spec.get("variability")),
    )


# ---------------------------------------------------------------------- worker processes of rollout_batch
_WORKER: ClothWorld | None = None


def _worker_init(spec: dict[str, Any]) -> None:
    """Build this process's world (and its nominal model) from ``spec`` (each worker keeps its
    compiled models between rollouts)."""
    global _WORKER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER = world_from_spec(spec)
    _ = _WORKER.sim


def _worker_rollout(controls: list[float], seed: int | None) -> dict[str, Any]:
    assert _WORKER is not None, "_worker_init has not run in this process"
    return _WORKER.rollout(Policy(np.asarray(controls, float)), seed=seed).to_dict()
