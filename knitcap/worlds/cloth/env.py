"""The cloth world as a gymnasium environment, ``knitcap/Cloth-v0``: one-step episodes.

import gymnasium
import knitcap.worlds.registration  # noqa: F401
env = gymnasium.make("knitcap/Cloth-v0")
obs, info = env.reset(seed=1)
obs, reward, terminated, truncated, info = env.step([0.8] * 6)
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from numpy.typing import ArrayLike

from knitcap.errors import KnitcapError
from knitcap.head.model import HeadModel
from knitcap.outcome import C_CONTACT, objective
from knitcap.policy.spline import DEGREE, PHI_MAX, Policy


class ClothEnv(gymnasium.Env):
    """The cloth world (:class:`~knitcap.worlds.cloth.world.ClothWorld`) as a one-step episode.

    Action: the N control points (Box [0, pi/2]^N, clipped). Observation: the head ellipsoid's
    semi-axes (a, b, c) in metres (constant within an environment). Reward: -f of eqs. (5), (6).
    Every episode terminates after one step; ``info`` holds ``outcome`` (:meth:`Outcome.to_dict`)
    and ``f``. The rollout's seed (it draws the world's variability) is drawn from the
    environment's ``np_random``, seeded by ``reset(seed=...)``. ``render_mode="rgb_array"``: after a
    step, :meth:`render` returns the final frame.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012 - gymnasium's convention

    def __init__(
        self,
        n_controls: int = 6,
        c_contact: float = C_CONTACT,
        head: HeadModel | None = None,
        render_mode: str | None = None,
        **params: Any,
    ) -> None:
        from knitcap.worlds.cloth.world import ClothWorld

        if n_controls < DEGREE + 1:
            raise KnitcapError(f"a cubic B-spline needs N >= 4 control points, got {n_controls}")
        if render_mode not in (None, "rgb_array"):
            raise KnitcapError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if render_mode == "rgb_array":
            import knitcap.worlds.cloth.render  # noqa: F401  (defaults MuJoCo to EGL before it loads)
        self.world = ClothWorld.from_params(head=head, **params)
        self.c_contact = float(c_contact)
        self.render_mode = render_mode
        self.action_space = gymnasium.spaces.Box(0.0, PHI_MAX, shape=(n_controls,), dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(0.0, 1.0, shape=(3,), dtype=np.float64)
        self._observation = np.asarray(self.world.head.ellipsoid.semi_axes, dtype=np.float64).copy()
        self._renderer: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._observation.copy(), {}

    def step(self, action: ArrayLike):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), 0.0, PHI_MAX)
        if a.shape != self.action_space.shape:
            raise KnitcapError(f"the action needs {self.action_space.shape[0]} control points, got {a.size}")
        seed = int(self.np_random.integers(0, 2**31))
        outcome = self.world.rollout(Policy(a), seed=seed)
        f = objective(outcome, self.c_contact)
        info = {"outcome": outcome.to_dict(), "f": f, "seed": seed}
        return self._observation.copy(), float(-f), True, False, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode != "rgb_array":
            return None
        from knitcap.worlds.cloth.render import FrameRecorder

        sim = self.world.sim
        if self._renderer is None:
            self._renderer = FrameRecorder(sim.model, sim.ellipsoid.center - 0.03 * sim.ellipsoid.w)
        return self._renderer.frame(sim.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.world.close()
