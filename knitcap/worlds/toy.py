"""The toy world of paper §VI: the knit-cap task reduced to regions of the (theta, phi) plane.

### Description

"A problem with the same policy parameterization, identical parameter dimensionality and range, as
well as a similarly structured objective function" (§VI). A policy is the clamped cubic B-spline
phi = B(theta) of :class:`~knitcap.policy.spline.Policy` with N control points in [0, pi/2]; its
path runs from the back pole (theta = 0) to the front pole (theta = pi). Nothing is simulated: the
path is checked against three regions (Fig. 6, drawn by :func:`plot_regions`):

* the **success tube** ``|phi - phi_c(theta)| <= h`` around the centre line
  ``phi_c(theta) = offset + amplitude * sin(frequency * theta + phase)``
  (default 0.7 + 0.15 sin(3 theta) rad: three changes of direction, which N = 4 control points
  cannot follow and N >= 5 can; the half-width h is calibrated in docs/toy-world.md);
* the **early-failure region** directly below the tube, ``phi < phi_c(theta) - h`` (too much
  contact: the cap slips out between the fingers);
* everything above the tube (too little contact: the cap drops when released at the end).

The geometry is data: ``knitcap/worlds/toy_geometry.json`` (:class:`ToyGeometry`). The world
takes any geometry object with the same four members (``theta``, the check grid; ``lower(theta)``
and ``upper(theta)``, the tube's edges; ``sigma_delay``), such as the members of the parametric
family of :mod:`knitcap.worlds.toy_family`; the rules below are the same for all of them.

### Outcome (what counts as success)

The path is sampled at ``theta_samples`` evenly spaced theta in [0, pi].

* every sample inside the tube: ``"successful"`` (f = -10 by eq. 5);
* some sample below the tube: ``"failed"`` with theta_fail = the entry angle (where the path first
  crosses the tube's lower edge, interpolated linearly between samples) plus the stochastic delay
  ``|N(0, sigma_delay^2)|``, at most pi;
* otherwise: ``"failed"`` at the end, theta_fail = pi.

phi_mean is the mean of phi over the same samples. ``details`` holds ``region`` ("tube", "below"
or "above"), ``theta_entry`` and ``delay`` (radians; None when the path never enters the
early-failure region).

### Randomness

Only the delay is random; it is drawn from ``numpy.random.default_rng(seed)``, so the same policy
and seed always give the same outcome, and :meth:`ToyWorld.rollout_batch` gives exactly what a
loop over :meth:`ToyWorld.rollout` gives.

### Gymnasium

:class:`ToyEnv` (``gymnasium.make("knitcap/Toy-v0")``) wraps the world as one-step episodes: the
action is the control-point vector, the observation a constant 0, the reward -f, and ``info``
holds the outcome (``info["outcome"]``, as :meth:`Outcome.to_dict`) and f.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.outcome import C_CONTACT, Outcome, objective
from knitcap.policy.spline import DEGREE, PHI_MAX, THETA_MAX, Policy, grid_design_matrix, validate_controls

FloatArray = NDArray[np.float64]
GEOMETRY_SCHEMA = "knitcap.toy-geometry/1"


@runtime_checkable
class TubeGeometry(Protocol):
    """What :class:`ToyWorld` needs of a geometry: the check grid, the tube's edges and the delay."""

    sigma_delay: float

    @property
    def theta(self) -> FloatArray:
        """The evenly spaced theta in [0, pi] at which paths are checked."""
        ...

    def lower(self, theta: ArrayLike) -> FloatArray:
        """The tube's lower edge (the upper edge of the early-failure region)."""
        ...

    def upper(self, theta: ArrayLike) -> FloatArray:
        """The tube's upper edge (above it a path fails at the release)."""
        ...


@dataclass(frozen=True)
class ToyGeometry:
    """The regions of the toy world (§VI, Fig. 6), all angles in radians."""

    offset: float = 0.7
    amplitude: float = 0.15
    frequency: float = 3.0
    phase: float = 0.0
    half_width: float = 0.115
    sigma_delay: float = math.pi / 16
    theta_samples: int = 181

    def __post_init__(self) -> None:
        for name in ("offset", "amplitude", "frequency", "phase", "half_width", "sigma_delay"):
            if not math.isfinite(getattr(self, name)):
                raise KnitcapError(f"toy geometry: {name} must be finite")
        if self.half_width <= 0:
            raise KnitcapError(f"toy geometry: half_width must be positive, got {self.half_width}")
        if self.sigma_delay < 0:
            raise KnitcapError(f"toy geometry: sigma_delay must be >= 0, got {self.sigma_delay}")
        if int(self.theta_samples) != self.theta_samples or self.theta_samples < 2:
            raise KnitcapError(
                f"toy geometry: theta_samples must be an integer >= 2, got {self.theta_samples}"
            )

    def center(self, theta: ArrayLike) -> FloatArray:
        """phi_c(theta), the centre line of the success tube."""
        t = np.asarray(theta, dtype=float)
        return self.offset + self.amplitude * np.sin(self.frequency * t + self.phase)

    def lower(self, theta: ArrayLike) -> FloatArray:
        """The tube's lower edge, phi_c - h (the upper edge of the early-failure region)."""
        return self.center(theta) - self.half_width

    def upper(self, theta: ArrayLike) -> FloatArray:
        """The tube's upper edge, phi_c + h."""
        return self.center(theta) + self.half_width

    @property
    def theta(self) -> FloatArray:
        """The evenly spaced theta at which paths are checked."""
        return np.linspace(0.0, THETA_MAX, int(self.theta_samples))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {
            "schema": GEOMETRY_SCHEMA,
            "tube_center": {k: d[k] for k in ("offset", "amplitude", "frequency", "phase")},
            "half_width": d["half_width"],
            "sigma_delay": d["sigma_delay"],
            "theta_samples": d["theta_samples"],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ToyGeometry:
        if not isinstance(data, dict) or data.get("schema") != GEOMETRY_SCHEMA:
            raise KnitcapError(f'a toy geometry needs "schema": "{GEOMETRY_SCHEMA}"')
        try:
            c = data["tube_center"]
            return cls(
                offset=float(c["offset"]),
                amplitude=float(c["amplitude"]),
                frequency=float(c["frequency"]),
                phase=float(c.get("phase", 0.0)),
                half_width=float(data["half_width"]),
                sigma_delay=float(data["sigma_delay"]),
                theta_samples=int(data.get("theta_samples", 181)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise KnitcapError(f"toy geometry: missing or bad field ({exc})") from None

    @classmethod
    def load(cls, path: str | Path | None = None) -> ToyGeometry:
        """Read a geometry file; None reads the project's fixed default (toy_geometry.json)."""
        if path is None:
            text = resources.files("knitcap.worlds").joinpath("toy_geometry.json").read_text("utf-8")
        else:
            try:
                text = Path(path).read_text("utf-8")
            except OSError as exc:
                raise KnitcapError(f"cannot read toy geometry {path}: {exc.strerror}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KnitcapError(f"toy geometry {path or 'default'} is not JSON: {exc.msg}") from None
        return cls.from_dict(data)


class ToyWorld:
    """The toy problem of paper §VI; see the module docstring for its contract. ``geometry`` is
    a :class:`ToyGeometry` (default: the project's file) or any :class:`TubeGeometry`."""

    name = "toy"

    def __init__(self, geometry: TubeGeometry | None = None) -> None:
        self.geometry = geometry if geometry is not None else ToyGeometry.load()
        g = self.geometry
        if not isinstance(g, TubeGeometry):
            raise KnitcapError("a toy geometry needs theta, lower(theta), upper(theta) and sigma_delay")
        self._theta = np.asarray(g.theta, dtype=float)
        n = self._theta.size
        if n < 2 or not np.allclose(self._theta, np.linspace(0.0, THETA_MAX, n), rtol=0, atol=1e-12):
            raise KnitcapError("a toy geometry's check grid theta must be evenly spaced on [0, pi]")
        self._lower = g.lower(self._theta)
        self._upper = g.upper(self._theta)

    @classmethod
    def from_params(
        cls,
        *,
        geometry: str | Path | None = None,
        half_width: float | None = None,
        sigma_delay: float | None = None,
    ) -> ToyWorld:
        """The world of :func:`knitcap.worlds.base.make_world`: the default geometry (or the file
        ``geometry``), optionally with another half-width or delay (radians)."""
        g = ToyGeometry.load(geometry)
        if half_width is not None:
            g = replace(g, half_width=float(half_width))
        if sigma_delay is not None:
            g = replace(g, sigma_delay=float(sigma_delay))
        return cls(g)

    def describe(self) -> dict[str, Any]:
        """The world's settings, as stored with a learning session."""
        g = self.geometry
        if hasattr(g, "to_dict"):
            return {"world": self.name, "geometry": g.to_dict()}
        return {"world": self.name, "geometry": {"type": type(g).__name__, "sigma_delay": g.sigma_delay}}

    # -- evaluation -------------------------------------------------------------------------------
    def paths(self, controls: ArrayLike) -> FloatArray:
        """phi on the check grid for each row of ``controls`` (m x N), shape (m, samples)."""
        c = np.atleast_2d(np.asarray(controls, dtype=float))
        b = grid_design_matrix(c.shape[1], int(self._theta.size))
        # an explicit product and sum (not BLAS) so that a path does not depend on the batch size
        return np.clip((c[:, None, :] * b[None, :, :]).sum(axis=2), 0.0, PHI_MAX)

    def in_success_region(self, policy: Policy | ArrayLike) -> bool:
        """Whether the whole path of ``policy`` (a Policy or a control vector) lies in the tube; the
        toy's stop rule applies this to the optimizer's mean (§VII-B)."""
        c = policy.controls if isinstance(policy, Policy) else validate_controls(policy)
        phi = self.paths(c)[0]
        return bool(np.all((phi >= self._lower) & (phi <= self._upper)))

    def _outcomes(self, controls: FloatArray, seeds: list[int | None]) -> list[Outcome]:
        phi = self.paths(controls)
        below = phi < self._lower
        above = phi > self._upper
        means = phi.mean(axis=1)
        out: list[Outcome] = []
        theta = self._theta
        for j in range(phi.shape[0]):
            if below[j].any():
                i = int(np.argmax(below[j]))
                if i == 0:
                    entry = 0.0
                else:  # linear interpolation of the crossing of phi - lower through zero
                    d0 = phi[j, i - 1] - self._lower[i - 1]
                    d1 = phi[j, i] - self._lower[i]
                    entry = float(theta[i - 1] + (theta[i] - theta[i - 1]) * d0 / (d0 - d1))
                delay = float(abs(np.random.default_rng(seeds[j]).normal(0.0, self.geometry.sigma_delay)))
                out.append(
                    Outcome(
                        "failed",
                        float(means[j]),
                        theta_fail=min(entry + delay, math.pi),
                        details={"region": "below", "theta_entry": entry, "delay": delay},
                    )
                )
            elif above[j].any():
                out.append(
                    Outcome(
                        "failed",
                        float(means[j]),
                        theta_fail=math.pi,
                        details={"region": "above", "theta_entry": None, "delay": None},
                    )
                )
            else:
                out.append(
                    Outcome(
                        "successful",
                        float(means[j]),
                        details={"region": "tube", "theta_entry": None, "delay": None},
                    )
                )
        return out

    def rollout(self, policy: Policy, *, seed: int | None = None) -> Outcome:
        """Check one policy's path against the regions (module docstring)."""
        return self._outcomes(policy.controls[None, :], [seed])[0]

    def rollout_batch(self, policies: list[Policy], seeds: list[int | None]) -> list[Outcome]:
        """The outcomes of many policies at once (vectorised); the same as a loop over rollout."""
        if len(policies) != len(seeds):
            raise KnitcapError(f"{len(policies)} policies but {len(seeds)} seeds")
        if not policies:
            return []
        sizes = {p.n_controls for p in policies}
        if len(sizes) != 1:
            raise KnitcapError("all policies of a batch need the same number of control points")
        return self._outcomes(np.stack([p.controls for p in policies]), list(seeds))


class ToyEnv(gymnasium.Env):
    """The toy world as a gymnasium environment (``knitcap/Toy-v0``): one-step episodes.

    Action: the N control points (Box [0, pi/2]^N). Observation: a constant 0 (Box [0, 1]^1; the
    task has no state). Reward: -f of eqs. (5), (6). Every episode terminates after one step;
    ``info`` holds ``outcome`` (:meth:`Outcome.to_dict`) and ``f``. The delay is drawn from the
    environment's ``np_random`` (seeded by ``reset(seed=...)``).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(
        self, n_controls: int = 6, c_contact: float = C_CONTACT, geometry: str | Path | None = None
    ) -> None:
        if n_controls < DEGREE + 1:
            raise KnitcapError(f"a cubic B-spline needs N >= 4 control points, got {n_controls}")
        self.world = ToyWorld.from_params(geometry=geometry)
        self.c_contact = float(c_contact)
        self.action_space = gymnasium.spaces.Box(0.0, PHI_MAX, shape=(n_controls,), dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float64)
        self._observation = np.zeros(1, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._observation.copy(), {}

    def step(self, action: ArrayLike):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), 0.0, PHI_MAX)
        seed = int(self.np_random.integers(0, 2**32))
        outcome = self.world.rollout(Policy(a), seed=seed)
        f = objective(outcome, self.c_contact)
        info = {"outcome": outcome.to_dict(), "f": f}
        return self._observation.copy(), float(-f), True, False, info


def plot_regions(
    geometry: ToyGeometry | None = None,
    paths: list[tuple[Policy | ArrayLike, str, str]] | None = None,
    ax: Any = None,
) -> Any:
    """Draw the toy's regions like the paper's Fig. 6: the success tube in green, the early-failure
    region in red, and optional paths given as (policy or control vector, colour, label).
    Returns the matplotlib Axes."""
    import matplotlib.pyplot as plt

    g = geometry if geometry is not None else ToyGeometry.load()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 3.6))
    theta = np.linspace(0.0, THETA_MAX, 400)
    lo, hi = g.lower(theta), g.upper(theta)
    ax.fill_between(
        theta,
        np.zeros_like(theta),
        np.clip(lo, 0, PHI_MAX),
        color="#e06666",
        alpha=0.55,
        label="early failure",
        linewidth=0,
    )
    ax.fill_between(
        theta,
        np.clip(lo, 0, PHI_MAX),
        np.clip(hi, 0, PHI_MAX),
        color="#6aa84f",
        alpha=0.6,
        label="success",
        linewidth=0,
    )
    ax.plot(theta, g.center(theta), color="#38761d", linewidth=0.8, linestyle=":")
    for policy, colour, label in paths or []:
        p = policy if isinstance(policy, Policy) else Policy(np.asarray(policy, dtype=float))
        t, phi = p.path(400)
        ax.plot(t, phi, color=colour, linewidth=2.0, label=label)
    ax.set_xlim(0.0, THETA_MAX)
    ax.set_ylim(0.0, PHI_MAX)
    ax.set_xticks([0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi])
    ax.set_xticklabels(["0", "π/4", "π/2", "3π/4", "π"])
    ax.set_yticks([0, math.pi / 8, math.pi / 4, 3 * math.pi / 8, math.pi / 2])
    ax.set_yticklabels(["0", "π/8", "π/4", "3π/8", "π/2"])
    ax.set_xlabel("θ (rad): back pole → front pole")
    ax.set_ylabel("φ (rad)")
    ax.legend(loc="upper right", fontsize=8)
    return ax


def minimax_fit(n_controls: int, geometry: Any = None) -> tuple[FloatArray, float]:
    """The N control points in [0, pi/2] whose path deviates least, in the worst case over the
    check grid, from the tube's centre line (a Chebyshev fit, solved as a linear programme), and
    that deviation. The tube of half-width h holds an N-point path if and only if the deviation
    is at most h; used by the calibration in docs/toy-world.md. ``geometry`` is a
    :class:`ToyGeometry` (default: the project's) or any object with an evenly spaced check grid
    ``theta`` on [0, pi] and a centre line ``center(theta)`` (the toy family's)."""
    from scipy.optimize import linprog

    g = geometry if geometry is not None else ToyGeometry.load()
    theta = np.asarray(g.theta, dtype=float)
    centre = np.asarray(g.center(theta), dtype=float)
    b = grid_design_matrix(int(n_controls), int(theta.size))
    m = b.shape[0]
    a_ub = np.block([[b, -np.ones((m, 1))], [-b, -np.ones((m, 1))]])
    res = linprog(
        np.r_[np.zeros(n_controls), 1.0],
        A_ub=a_ub,
        b_ub=np.r_[centre, -centre],
        bounds=[(0.0, PHI_MAX)] * n_controls + [(0.0, None)],
    )
    if not res.success:  # pragma: no cover - the programme is always feasible
        raise KnitcapError(f"minimax fit failed: {res.message}")
    return np.asarray(res.x[:n_controls]), float(res.fun)


def save_regions_figure(out: str | Path, geometry: ToyGeometry | None = None) -> None:
    """Fig. 6 for the toy world: the regions and three example paths (success in blue, early
    failure in pink, failure at the end in orange), written as PNG to ``out``."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.fileio import write_bytes_atomic

    g = geometry if geometry is not None else ToyGeometry.load()
    world = ToyWorld(g)
    success, _ = minimax_fit(6, g)
    early = np.array([1.2, 1.0, 0.15, 0.3, 0.9, 1.0])
    late = np.array([1.35, 1.2, 0.85, 0.95, 1.25, 1.3])
    paths = []
    for controls, colour, name in (
        (success, "#1f4e9c", "success"),
        (early, "#d5649b", "early failure"),
        (late, "#e69138", "failure at the end"),
    ):
        o = world.rollout(Policy(controls), seed=0)
        where = "" if o.theta_fail is None else f", θ_fail = {o.theta_fail:.2f}"
        paths.append((controls, colour, f"{name} ({o.label}{where})"))
    fig, ax = plt.subplots(figsize=(7.0, 4.6), constrained_layout=True)
    plot_regions(g, paths, ax=ax)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8)
    ax.set_title(
        f"toy world: φ_c = {g.offset} + {g.amplitude} sin({g.frequency:g} θ), half-width {g.half_width} rad"
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), out)
