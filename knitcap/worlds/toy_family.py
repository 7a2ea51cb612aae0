"""A parametric family of toy worlds (beyond the paper): many tubes, delays and noise levels.

### Description

The toy of paper §VI (:mod:`knitcap.worlds.toy`) is one success tube; a learner tuned on it may
hold only there. This module draws, from a seed, as many others as wanted. Member ``world`` of a
family is a :class:`~knitcap.worlds.toy.ToyWorld` on a :class:`FamilyGeometry`, wrapped in the
label noise of :class:`~knitcap.worlds.noisy.NoisyWorld` (mode ``"flip"``):

* **tube centre line** phi_c(theta) = base + a sum of one to three smooth shapes, each a
  Gaussian *bump* ``a exp(-((theta - mu) / s)^2 / 2)`` (|a| in [0.08, 0.3] rad, mu in [0, pi],
  s in [0.25, 0.6]) or a *ramp* ``a (1 + tanh((theta - mu) / s)) / 2`` (|a| in [0.1, 0.4] rad, mu in
  [0.6, pi - 0.6], s in [0.15, 0.5]), either sign; the base is drawn so that phi_c lies in
  :data:`CENTRE_RANGE` = [0.3, 1.3] rad everywhere;
* **half-width** h uniform in :data:`HALF_WIDTH_RANGE` = [0.08, 0.16] rad;
* **feedback delay** sigma_delay uniform in :data:`DELAY_RANGE` = [0, pi/4] rad, used as the toy
  uses it (theta_fail = entry angle + \\|N(0, sigma_delay^2)\\|, at most pi);
* **label noise** uniform in :data:`NOISE_RANGE` = [0, 0.1]: with that probability a success is
  reported as a failure at an angle uniform in [0, pi], and a failure as a success;
* **a second failure mode** in a share :data:`CEILING_SHARE` of the worlds: a *ceiling* in the
  middle of the path, where the tube's upper edge is lowered by ``depth exp(-((theta - mu) / s)^2
  / 2)`` (depth in [0.3 h, 0.8 h], mu in [pi/3, 2pi/3], s in [0.2, 0.4]): a path that is too high
  there fails at the release (theta_fail = pi) although it lies in the tube's nominal band.

Every member is **feasible for N = 6**: some 6-point path stays at least :data:`MIN_SLACK` rad
inside both edges at every check angle (:func:`band_slack`, a linear programme; for a tube without
a ceiling it equals h minus the deviation of :func:`~knitcap.worlds.toy.minimax_fit`). A draw that
is not (or whose centre line does not fit in the range) is drawn again from the same stream.

Two families with the same distribution and different seeds (:data:`FAMILIES`): ``tuning``, on
which learners may be tuned, and ``held-out``, on which they are only measured.

### Outcome

As the toy (:mod:`knitcap.worlds.toy`): every check sample inside the band: ``"successful"``;
some sample below the lower edge: ``"failed"`` at the entry angle plus the delay; otherwise
(above the upper edge, or the ceiling, somewhere): ``"failed"`` at theta_fail = pi. Then the label
noise. ``details`` holds the toy's ``region``, ``theta_entry`` and ``delay``, and for a corrupted
label ``noise``, ``true_label`` and ``true_theta_fail``. ``in_success_region(controls)`` is the
truth (the stop rule of §VII-B, robot-free): the whole path in the band.

### Randomness

The world itself is drawn from ``numpy.random.SeedSequence([family seed, world, 0])`` (the
shape, redrawn until feasible) and ``[family seed, world, 1]`` (delay, noise, whether it has a
ceiling), so a world's delay and noise do not depend on how many shapes were refused. A rollout
draws its delay from ``default_rng(seed)`` (the toy's) and its label noise from
``[seed, knitcap.seeds.LABEL_NOISE]``; the same policy and seed give the same outcome, and
``rollout_batch`` gives what a loop over ``rollout`` gives.

### Parameters

``make_world("toy-family", family="held-out", world=17)``: ``family`` (``tuning`` or
``held-out``), ``world`` (an integer >= 0), and optional overrides of the drawn ``sigma_delay``
(rad), ``label_noise`` (a probability) and ``second_mode`` (true or false: with or without the
ceiling; a world drawn without one gets the ceiling its stream would have given it).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from knitcap.checks import check_choice, check_float, check_int
from knitcap.errors import KnitcapError
from knitcap.outcome import Outcome
from knitcap.policy.spline import PHI_MAX, THETA_MAX, Policy, grid_design_matrix, validate_controls
from knitcap.worlds.noisy import NoisyWorld, corrupt
from knitcap.worlds.toy import ToyWorld

FloatArray = NDArray[np.float64]
GEOMETRY_SCHEMA = "knitcap.toy-family-geometry/1"

FAMILIES: dict[str, int] = {"tuning": 160_001, "held-out": 160_002}
"""The two families and their seeds (the same distribution; never tune on ``held-out``)."""
CENTRE_RANGE = (0.3, 1.3)
HALF_WIDTH_RANGE = (0.08, 0.16)
DELAY_RANGE = (0.0, math.pi / 4)
NOISE_RANGE = (0.0, 0.1)
CEILING_SHARE = 0.3
"""The share of worlds with the second failure mode (a ceiling in the middle)."""
MIN_SLACK = 0.03
"""rad: a 6-point path must fit with at least this margin to both edges (module docstring)."""
N_FEASIBLE = 6
THETA_SAMPLES = 181
WORLD_MAX = 10**9
_ATTEMPTS = 10_000

__all__ = [
    "FAMILIES",
    "FamilyGeometry",
    "NoisyWorld",
    "Shape",
    "ToyFamilyWorld",
    "band_slack",
    "draw_geometry",
]


@dataclass(frozen=True)
class Shape:
    """One smooth part of a centre line: a Gaussian ``bump`` or a tanh ``ramp`` (module docstring),
    amplitude and width in radians, centre mu on the theta axis."""

    kind: str
    amplitude: float
    centre: float
    width: float

    def __post_init__(self) -> None:
        check_choice("a shape's kind", self.kind, ("bump", "ramp"))
        check_float("a shape's amplitude", self.amplitude, -PHI_MAX, PHI_MAX)
        check_float("a shape's centre", self.centre, -THETA_MAX, 2 * THETA_MAX)
        check_float("a shape's width", self.width, 0.0, THETA_MAX, low_open=True)

    def __call__(self, theta: ArrayLike) -> FloatArray:
        t = (np.asarray(theta, dtype=float) - self.centre) / self.width
        if self.kind == "bump":
            return self.amplitude * np.exp(-0.5 * t * t)
        return self.amplitude * 0.5 * (1.0 + np.tanh(t))


@dataclass(frozen=True)
class FamilyGeometry:
    """The regions of one member of the family (module docstring), all angles in radians. It
    has what :class:`~knitcap.worlds.toy.ToyWorld` needs (``theta``, ``lower``, ``upper``,
    ``sigma_delay``) and a ``center`` for :func:`~knitcap.worlds.toy.minimax_fit`."""

    base: float
    shapes: tuple[Shape, ...]
    half_width: float
    sigma_delay: float
    ceiling: Shape | None = None
    theta_samples: int = THETA_SAMPLES

    def __post_init__(self) -> None:
        check_float("the base height", self.base, 0.0, PHI_MAX)
        check_float("the half-width", self.half_width, 0.0, PHI_MAX, low_open=True)
        check_float("sigma_delay", self.sigma_delay, 0.0, THETA_MAX)
        check_int("theta_samples", self.theta_samples, 2, 100_001)
        object.__setattr__(self, "shapes", tuple(self.shapes))
        if self.ceiling is not None and (self.ceiling.kind != "bump" or self.ceiling.amplitude < 0):
            raise KnitcapError("the ceiling must be a bump of positive depth")

    @property
    def theta(self) -> FloatArray:
        """The evenly spaced theta at which paths are checked."""
        return np.linspace(0.0, THETA_MAX, int(self.theta_samples))

    def center(self, theta: ArrayLike) -> FloatArray:
        """phi_c(theta): the base plus the shapes."""
        t = np.asarray(theta, dtype=float)
        out = np.full(t.shape, float(self.base))
        for s in self.shapes:
            out = out + s(t)
        return out

    def lower(self, theta: ArrayLike) -> FloatArray:
        """The lower edge phi_c - h (below it: early failure)."""
        return self.center(theta) - self.half_width

    def upper(self, theta: ArrayLike) -> FloatArray:
        """The upper edge phi_c + h, lowered by the ceiling where there is one."""
        up = self.center(theta) + self.half_width
        if self.ceiling is not None:
            up = up - self.ceiling(theta)
        return up

    def to_dict(self) -> dict[str, Any]:
        """JSON (schema ``knitcap.toy-family-geometry/1``)."""
        return {
            "schema": GEOMETRY_SCHEMA,
            "base": self.base,
            "shapes": [asdict(s) for s in self.shapes],
            "half_width": self.half_width,
            "sigma_delay": self.sigma_delay,
            "ceiling": None if self.ceiling is None else asdict(self.ceiling),
            "theta_samples": self.theta_samples,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FamilyGeometry:
        """The inverse of :meth:`to_dict`."""
        if not isinstance(data, dict) or data.get("schema") != GEOMETRY_SCHEMA:
            raise KnitcapError(f'a toy-family geometry needs "schema": "{GEOMETRY_SCHEMA}"')
        try:
            ceiling = data.get("ceiling")
            return cls(
                base=float(data["base"]),
                shapes=tuple(Shape(**s) for s in data["shapes"]),
                half_width=float(data["half_width"]),
                sigma_delay=float(data["sigma_delay"]),
                ceiling=None if ceiling is None else Shape(**ceiling),
                theta_samples=int(data.get("theta_samples", THETA_SAMPLES)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise KnitcapError(f"toy-family geometry: missing or bad field ({exc})") from None


def band_slack(n_controls: int, geometry: Any) -> tuple[FloatArray, float]:
    """The N control points in [0, pi/2] whose path stays deepest inside the band [lower,
    upper] of ``geometry`` on its check grid, and that depth t (the largest t with lower + t <=
    B x <= upper - t at every check angle; a linear programme). The band holds an N-point path
    if and only if t >= 0, and then it holds every path within t of this one (sup norm), so the
    success region contains a cube of half-side t in control space (the B-spline weights are
    non-negative and sum to one). For a symmetric tube t = h - the deviation of
    :func:`~knitcap.worlds.toy.minimax_fit`."""
    n = check_int("the number of control points", n_controls, 4, 50)
    theta = np.asarray(geometry.theta, dtype=float)
    lo = np.asarray(geometry.lower(theta), dtype=float)
    hi = np.asarray(geometry.upper(theta), dtype=float)
    b = grid_design_matrix(n, int(theta.size))
    m = b.shape[0]
    ones = np.ones((m, 1))
    res = linprog(
        np.r_[np.zeros(n), -1.0],
        A_ub=np.block([[-b, ones], [b, ones]]),
        b_ub=np.r_[-lo, hi],
        bounds=[(0.0, PHI_MAX)] * n + [(None, None)],
        method="highs",
    )
    if not res.success:  # pragma: no cover - t is free, so the programme is always feasible
        raise KnitcapError(f"band fit failed: {res.message}")
    return np.asarray(res.x[:n]), float(-res.fun)


def _draw_shape(rng: np.random.Generator) -> Shape:
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if rng.random() < 0.5:
        return Shape(
            "bump", sign * rng.uniform(0.08, 0.35), rng.uniform(0.0, THETA_MAX), rng.uniform(0.15, 0.6)
        )
    return Shape(
        "ramp", sign * rng.uniform(0.1, 0.4), rng.uniform(0.6, THETA_MAX - 0.6), rng.uniform(0.15, 0.5)
    )


@dataclass(frozen=True)
class Member:
    """A drawn member: its geometry, label noise and the margin of its best 6-point path."""

    family: str
    world: int
    geometry: FamilyGeometry
    label_noise: float
    slack: float
    attempts: int = field(default=1, compare=False)


@lru_cache(maxsize=4096)
def draw_geometry(family: str, world: int) -> Member:
    """Member ``world`` of ``family`` (module docstring: the draw and its streams)."""
    family = check_choice("the family", family, tuple(FAMILIES))
    world = check_int("the world", world, 0, WORLD_MAX)
    seed = FAMILIES[family]
    env = np.random.default_rng(np.random.SeedSequence([seed, world, 1]))
    sigma_delay = float(env.uniform(*DELAY_RANGE))
    noise = float(env.uniform(*NOISE_RANGE))
    has_ceiling = bool(env.random() < CEILING_SHARE)
    depth_share, mu_c, s_c = (
        env.uniform(0.3, 0.8),
        env.uniform(THETA_MAX / 3, 2 * THETA_MAX / 3),
        env.uniform(0.2, 0.4),
    )
    rng = np.random.default_rng(np.random.SeedSequence([seed, world, 0]))
    theta = np.linspace(0.0, THETA_MAX, THETA_SAMPLES)
    for attempt in range(1, _ATTEMPTS + 1):
        shapes = tuple(_draw_shape(rng) for _ in range(int(rng.integers(1, 5))))
        h = float(rng.uniform(*HALF_WIDTH_RANGE))
        u = float(rng.random())
        part = sum((s(theta) for s in shapes), np.zeros_like(theta))
        lo_b, hi_b = CENTRE_RANGE[0] - part.min(), CENTRE_RANGE[1] - part.max()
        if lo_b > hi_b:
            continue
        ceiling = Shape("bump", float(depth_share * h), float(mu_c), float(s_c)) if has_ceiling else None
        g = FamilyGeometry(float(lo_b + u * (hi_b - lo_b)), shapes, h, sigma_delay, ceiling)
        _, slack = band_slack(N_FEASIBLE, g)
        if slack >= MIN_SLACK:
            return Member(family, world, g, noise, slack, attempt)
    raise KnitcapError(f"no feasible member {world} of the {family} family")  # pragma: no cover


class ToyFamilyWorld:
    """Member ``world`` of the toy family ``family`` (module docstring for the contract)."""

    name = "toy-family"

    def __init__(self, member: Member) -> None:
        self.member = member
        self.toy = ToyWorld(member.geometry)
        self.label_noise = float(member.label_noise)

    @classmethod
    def from_params(
        cls,
        *,
        family: str = "tuning",
        world: int = 0,
        sigma_delay: float | None = None,
        label_noise: float | None = None,
        second_mode: bool | None = None,
    ) -> ToyFamilyWorld:
        """The world of :func:`knitcap.worlds.base.make_world` (module docstring, *Parameters*)."""
        m = draw_geometry(family, world)
        g = m.geometry
        if sigma_delay is not None:
            g = replace(g, sigma_delay=check_float("sigma_delay", sigma_delay, 0.0, THETA_MAX))
        if second_mode is not None:
            if not isinstance(second_mode, bool):
                raise KnitcapError(f"second_mode must be true or false, got {second_mode!r}")
            g = replace(g, ceiling=_ceiling_of(m) if second_mode else None)
        noise = m.label_noise if label_noise is None else check_float("label_noise", label_noise, 0.0, 1.0)
        if g.ceiling != m.geometry.ceiling:
            _, slack = band_slack(N_FEASIBLE, g)
            if slack < 0:
                raise KnitcapError(
                    f"world {world} of the {family} family with these overrides holds no 6-point path"
                )
            m = replace(m, slack=slack)
        m = replace(m, geometry=g)
        return cls(replace(m, label_noise=noise))

    @property
    def geometry(self) -> FamilyGeometry:
        return self.member.geometry

    @property
    def parameters(self) -> dict[str, Any]:
        """The world's numbers, flat (for a study's table)."""
        g = self.geometry
        c = g.center(g.theta)
        return {
            "family": self.member.family,
            "world": self.member.world,
            "half_width": g.half_width,
            "sigma_delay": g.sigma_delay,
            "label_noise": self.label_noise,
            "second_mode": g.ceiling is not None,
            "slack": self.member.slack,
            "shapes": len(g.shapes),
            "centre_min": float(c.min()),
            "centre_max": float(c.max()),
        }

    def describe(self) -> dict[str, Any]:
        """The world's settings, as stored with a learning session."""
        return {
            "world": self.name,
            "family": self.member.family,
            "member": self.member.world,
            "label_noise": self.label_noise,
            "slack": self.member.slack,
            "geometry": self.geometry.to_dict(),
        }

    def in_success_region(self, policy: Policy | ArrayLike) -> bool:
        """Whether the whole path lies in the band (the truth; the stop rule of §VII-B)."""
        c = policy.controls if isinstance(policy, Policy) else validate_controls(policy)
        return self.toy.in_success_region(c)

    def rollout(self, policy: Policy, *, seed: int | None = None) -> Outcome:
        """The toy's outcome of the path, then the label noise (module docstring)."""
        return corrupt(self.toy.rollout(policy, seed=seed), seed, self.label_noise, "flip")

    def rollout_batch(self, policies: list[Policy], seeds: list[int | None]) -> list[Outcome]:
        """:meth:`rollout` for a batch (vectorised paths), the same as a loop."""
        outs = self.toy.rollout_batch(policies, seeds)
        return [corrupt(o, s, self.label_noise, "flip") for o, s in zip(outs, seeds, strict=True)]

    def __repr__(self) -> str:
        return f"ToyFamilyWorld({json.dumps(self.parameters)})"


def _ceiling_of(member: Member) -> Shape:
    """The ceiling the world's stream gives it (drawn for every world, used by some)."""
    env = np.random.default_rng(np.random.SeedSequence([FAMILIES[member.family], member.world, 1]))
    env.uniform(*DELAY_RANGE), env.uniform(*NOISE_RANGE), env.random()
    depth_share, mu_c, s_c = (
        env.uniform(0.3, 0.8),
        env.uniform(THETA_MAX / 3, 2 * THETA_MAX / 3),
        env.uniform(0.2, 0.4),
    )
    return Shape("bump", float(depth_share * member.geometry.half_width), float(mu_c), float(s_c))
