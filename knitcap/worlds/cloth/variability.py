"""What varies from one rollout to the next on a real robot, sampled per rollout (issue 15).

The paper names the sources (§VII-C): the experimenter places the cap between thumb and forefinger
before each rollout, the friction of fabric on the head and on the fingertips is not known, and the
head model comes from one noisy depth frame (§III). :class:`Variability` gives each a range; from
a rollout's seed :meth:`Variability.draw` takes one :class:`Conditions` (stream
``[seed, CONDITIONS_TAG]``, so the same seed gives the same conditions in any process). The ranges
and where they come from (see ``docs/cloth-world.md``, "Variability"):

* ``head_friction`` (uniform, absolute): the friction coefficient of the knit on the head. Textile
  on human skin: static 0.31 +- 0.07 (dorsal forearm) to 0.90 +- 0.19 (chest) for one cotton
  textile (Temel, Johnson and Lloyd 2022, Tribology Letters 70, 1); fabrics for medical use on skin
  0.3-0.7 (Vilhena and Ramalho 2016, Lubricants 4(1), 6). A knit on styrofoam, skin or short hair
  lies in that span; the default 0.6-1.0 keeps the simulated task solvable (below about 0.6 the
  simulated cap slides off at the release at every constant path) around the model's nominal 0.8.
* ``finger_friction`` (uniform, absolute): the fabric on the fingertips. The pinch holds until its
  tangential force exceeds mu times the grip; the world's ``slip_force`` (5 N) is the threshold at
  ``FINGER_FRICTION_NOMINAL`` = 0.8, so a rollout's threshold is ``slip_force * mu / 0.8``. Grasping
  surfaces from medical tape to sandpaper span static mu 0.36-1.17 (Table 1 of the open-access
  article PMC4808115); the friction of rubber gripper coatings on polyester textiles depends on the
  rubber's hardness and roughness (Shahd, Hassouna, Abou-Hashema and Ali, J. Eng. Sci. Technol.,
  Minia University). Default 0.65-0.95 (+-19 % of the threshold).
* ``cap_size`` (uniform factor on the rim radius and the cap's length, rounded to
  ``cap_size_step``; one compiled model per size, cached): knitted hats are made 10-15 % smaller
  than the head (negative ease, knitgrammer.com's head-size chart) or 5-10 cm smaller (2-4 inches,
  quiltnparty.com), adult heads 53-61 cm around (Craft Yarn Council's head-circumference chart), and
  a knit grows and recovers with wear; default +-3 % (+-1.4 cm of the 45 cm rim).
* ``stiffness`` (log-uniform factor on the shell's Young's modulus): the initial modulus of weft-knitted
  fabric differs by a factor of 1.6 between the course and the wale direction (0.22 against
  0.36 MPa; Chen et al. 2021, Fibers and Polymers 22, 1153) and falls after washing and heat setting;
  the simulated shell is isotropic, so its modulus is uncertain by that much: default x0.75-1.33.
* ``rim_offset``, ``twist``, ``depth`` (uniform): the placement of the cap in the hands. Each hand's
  grip lies up to ``rim_offset`` (m) along the rim from its nominal point (36 degrees from the rim
  top), both grips turn together by up to ``twist`` (rad) about the cap's axis, and each holds
  ``depth`` (m) of fabric over its thumb (the rim edge that far beyond the fingertip). The held
  rim vertex is moved to that offset from the fingertip (an anchor in the hand's frame, turning
  with the hand), in the first 0.1 s of the rollout. Defaults: 8 mm, 4 degrees, 0-12 mm (a
  fingertip is about 15 mm wide).
* ``perception`` (Gaussian): the perceived head, from which the policy's trajectory is planned, is
  the policy head with the error of the §III pipeline as measured on rendered clouds
  (:data:`PERCEPTION_ERROR`, measured by ``knitcap study cloth-perception``: centre offset,
  semi-axis ratios and rotation, mean and SD of each over 10 placements); ``perception_scale``
  multiplies the SDs. The physics keeps the true head. The model is fixed data of the benchmark,
  like the friction ranges: it was measured with the pipeline of issue 13's redesign (commit
  c58802e, ``docs/results/cloth-perception-model.json``); the pipeline since improved (issue 14),
  and ``docs/results/cloth-perception.json`` is today's re-measurement. Changing the constants
  changes every rollout's draws, so it is a new version of the benchmark.

:data:`DETERMINISTIC` switches everything off (the nominal world, for debugging).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap import seeds
from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]

VARIABILITY_SCHEMA = "knitcap.cloth-variability/1"
#: the seed stream of a rollout's conditions: ``[rollout seed, CONDITIONS_TAG]``
CONDITIONS_TAG = 13
#: the fingertip friction at which the world's ``slip_force`` is the pinch's threshold
FINGER_FRICTION_NOMINAL = 0.8

#: The §III pipeline's error on the rendered mannequin in the true head's frame (m, log ratio, rad):
#: ``knitcap study cloth-perception --trials 10 --seed 0`` with the pipeline of commit c58802e
#: (docs/results/cloth-perception-model.json; module docstring).
PERCEPTION_ERROR: dict[str, tuple[float, float]] = {
    "du": (0.00011875428019774745, 0.0003166061218707805),
    "dv": (0.0003461627291009202, 0.0009740359015572894),
    "dw": (0.0014224820583555267, 0.0013251913785486127),
    "log_a": (0.01327557839928534, 0.010201011334502944),
    "log_bc": (-0.015493779032380358, 0.014785974338773834),
    "rot_u": (-0.005236154959614084, 0.011036505803429091),
    "rot_v": (-7.824330663380276e-05, 0.0002078427817191695),
    "rot_w": (-0.0007655565593092124, 0.024579803809404176),
}


def _pair(name: str, value: Any, low: float, high: float) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise KnitcapError(f"variability {name} must be a [low, high] pair or null, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi <= high):
        raise KnitcapError(
            f"variability {name} must satisfy {low} <= low <= high <= {high}, got [{lo}, {hi}]"
        )
    return (lo, hi)


@dataclass(frozen=True)
class Conditions:
    """The conditions of one rollout (see the module docstring). ``head_friction`` None keeps the
    model's; ``slip_factor`` multiplies the slip threshold; ``cap_scale`` picks the cap model;
    ``stiffness`` multiplies the shell's modulus; ``grip_offsets`` (2, 2) are (along the rim, over
    the thumb) in metres for the left and the right hand; ``perception`` the nine errors of the
    perceived head (:data:`PERCEPTION_ERROR`'s keys, ``log_bc`` applied to b and c)."""

    head_friction: float | None = None
    slip_factor: float = 1.0
    cap_scale: float = 1.0
    stiffness: float = 1.0
    grip_offsets: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    perception: dict[str, float] | None = None

    @property
    def nominal_physics(self) -> bool:
        """Whether the simulation runs exactly as without variability (perception aside)."""
        return (
            self.head_friction is None
            and self.slip_factor == 1.0
            and self.cap_scale == 1.0
            and self.stiffness == 1.0
            and not any(x for g in self.grip_offsets for x in g)
        )

    def perceived(self, ellipsoid: Ellipsoid) -> Ellipsoid:
        """``ellipsoid`` as the pipeline would perceive it under these conditions."""
        if not self.perception:
            return ellipsoid
        from scipy.spatial.transform import Rotation

        e = self.perception
        rot = np.asarray(ellipsoid.head2world, float)
        center = np.asarray(ellipsoid.center, float) + rot @ np.array([e["du"], e["dv"], e["dw"]])
        turned = rot @ Rotation.from_rotvec([e["rot_u"], e["rot_v"], e["rot_w"]]).as_matrix()
        axes = np.asarray(ellipsoid.semi_axes, float) * np.exp([e["log_a"], e["log_bc"], e["log_bc"]])
        return Ellipsoid.from_rotation(center, turned, axes)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["grip_offsets"] = [list(g) for g in self.grip_offsets]
        return d


NOMINAL = Conditions()


@dataclass(frozen=True)
class Variability:
    """The ranges of the per-rollout variability (module docstring); None or 0 switches one off."""

    head_friction: tuple[float, float] | None = (0.6, 1.0)
    finger_friction: tuple[float, float] | None = (0.65, 0.95)
    cap_size: tuple[float, float] | None = (0.97, 1.03)
    cap_size_step: float = 0.01
    stiffness: tuple[float, float] | None = (0.75, 1.0 / 0.75)
    rim_offset: float = 0.008
    twist: float = math.radians(4.0)
    depth: tuple[float, float] | None = (0.0, 0.012)
    perception: bool = True
    perception_scale: float = 1.0

    def __post_init__(self) -> None:
        checks = {
            "head_friction": (0.01, 5.0),
            "finger_friction": (0.01, 5.0),
            "cap_size": (0.8, 1.2),
            "stiffness": (0.1, 10.0),
            "depth": (0.0, 0.03),
        }
        for name, (lo, hi) in checks.items():
            object.__setattr__(self, name, _pair(name, getattr(self, name), lo, hi))
        for name, hi in (("rim_offset", 0.02), ("twist", math.radians(15.0)), ("perception_scale", 10.0)):
            v = getattr(self, name)
            if not (
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= hi
            ):
                raise KnitcapError(f"variability {name} must lie in [0, {hi:.4g}], got {v!r}")
        step = self.cap_size_step
        if not (isinstance(step, int | float) and math.isfinite(step) and 0.001 <= step <= 0.1):
            raise KnitcapError(f"variability cap_size_step must lie in [0.001, 0.1], got {step!r}")
        if not isinstance(self.perception, bool):
            raise KnitcapError(f"variability perception must be true or false, got {self.perception!r}")

    @property
    def enabled(self) -> bool:
        """Whether anything varies."""
        return self != DETERMINISTIC and any(
            (
                self.head_friction is not None,
                self.finger_friction is not None,
                self.cap_size is not None and self.cap_size[0] != self.cap_size[1],
                self.stiffness is not None,
                self.rim_offset > 0,
                self.twist > 0,
                self.depth is not None and self.depth[1] > 0,
                self.perception and self.perception_scale > 0,
            )
        )

    def draw(self, seed: int | None, rim_radius: float) -> Conditions:
        """The conditions of the rollout with ``seed`` (None: the nominal ones). ``rim_radius`` (m)
        turns the twist into a distance along the rim."""
        if seed is None or not self.enabled:
            return NOMINAL
        rng = seeds.generator(int(seed), CONDITIONS_TAG)
        # a fixed number of draws in a fixed order, whatever is switched off (the streams stay aligned)
        u = [float(x) for x in rng.uniform(0.0, 1.0, size=9)]
        z = [float(x) for x in rng.standard_normal(len(PERCEPTION_ERROR))]

        def lerp(r: tuple[float, float] | None, x: float) -> float | None:
            return None if r is None else float(r[0] + (r[1] - r[0]) * x)

        mu = lerp(self.head_friction, u[0])
        mu_f = lerp(self.finger_friction, u[1])
        scale = 1.0
        if self.cap_size is not None:
            raw = float(lerp(self.cap_size, u[2]))  # type: ignore[arg-type]
            scale = round(round(raw / self.cap_size_step) * self.cap_size_step, 10)
        stiff = 1.0
        if self.stiffness is not None:
            lo, hi = math.log(self.stiffness[0]), math.log(self.stiffness[1])
            stiff = math.exp(lo + (hi - lo) * u[3])
        shift = rim_radius * self.twist * (2.0 * u[4] - 1.0)
        along = [self.rim_offset * (2.0 * u[5 + i] - 1.0) + shift for i in range(2)]
        over = [float(lerp(self.depth, u[7 + i]) or 0.0) for i in range(2)]
        perception = None
        if self.perception and self.perception_scale > 0:
            perception = {
                k: m + self.perception_scale * s * float(zi)
                for (k, (m, s)), zi in zip(PERCEPTION_ERROR.items(), z, strict=True)
            }
        return Conditions(
            head_friction=mu,
            slip_factor=1.0 if mu_f is None else mu_f / FINGER_FRICTION_NOMINAL,
            cap_scale=scale,
            stiffness=stiff,
            grip_offsets=((along[0], over[0]), (along[1], over[1])),
            perception=perception,
        )

    def with_changes(self, **changes: Any) -> Variability:
        """A copy with some ranges changed (validated again); unknown names are an error."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise KnitcapError(
                f"unknown variability parameter(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})"
            )
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"schema": VARIABILITY_SCHEMA}
        for f in fields(self):
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d

    @classmethod
    def from_value(cls, value: Any) -> Variability:
        """A variability from a JSON value: None or "default" (the benchmark's), "none" or False
        (:data:`DETERMINISTIC`), a dict of changes to the default (``schema`` allowed), or an
        instance."""
        if isinstance(value, Variability):
            return value
        if value is None or value == "default" or value is True:
            return cls()
        if value is False or value == "none" or value == "deterministic":
            return DETERMINISTIC
        if isinstance(value, dict):
            d = dict(value)
            schema = d.pop("schema", VARIABILITY_SCHEMA)
            if schema != VARIABILITY_SCHEMA:
                raise KnitcapError(f"variability: schema is {schema!r}, expected {VARIABILITY_SCHEMA!r}")
            return cls().with_changes(**d)
        raise KnitcapError(
            f"variability must be 'default', 'none' or an object of ranges, got {type(value).__name__}"
        )


DETERMINISTIC = Variability(
    head_friction=None,
    finger_friction=None,
    cap_size=None,
    stiffness=None,
    rim_offset=0.0,
    twist=0.0,
    depth=None,
    perception=False,
)
"""No variability: every rollout in the nominal world (``--deterministic``)."""
