"""The cloth world's parameters: a frozen, validated :class:`ClothParams` (what varies from one
rollout to the next is :mod:`knitcap.worlds.cloth.variability`).

Every length is in metres, every time in seconds, every force in newtons (SI inside).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from knitcap.errors import KnitcapError

PARAMS_SCHEMA = "knitcap.cloth-params/1"


@dataclass(frozen=True)
class ClothParams:
    """Everything that defines a cloth-world rollout except the head and the policy.

    Simulation: ``timestep``, ``solver_iterations``, ``solver_tolerance``. Cap: an open cylinder of
    ``cap_length`` with a hemispherical crown, rim radius ``cap_rim_radius``, ``cap_around`` vertices
    around, ``cap_body_rings`` rings on the cylinder (rim and top included) and ``cap_crown_rings``
    on the crown; an elastic shell (``cap_young`` Pa, ``cap_poisson``, ``cap_thickness``,
    ``cap_damping``), ``cap_mass`` kg, collision radius ``cap_radius``. Contact: ``friction``.
    Hands: pinch the rim ``pinch_angle`` rad either side of its top; a slip when the pinch force,
    low-passed over ``force_filter`` s, exceeds ``slip_force``. Path: ``path_duration`` s,
    ``trajectory_samples`` poses, fingertips ``delta`` m off the ellipsoid. After the release:
    settle up to ``settle_time`` s, a nod of the head (gravity tilted by ``disturb_accel`` m/s^2 back
    then forth along v for ``disturb_time`` s), settle up to ``after_time`` s. On the head: the rim
    encircles the head, the crown is up and covers at least ``on_head_coverage``. "Perfect": rim
    height spread below ``perfect_rim_spread`` m, crown coverage at least ``perfect_coverage``, no
    folded rim column, the rim's centroid at most ``perfect_rim_height`` times c above the centre.
    """

    timestep: float = 0.007
    solver_iterations: int = 15
    solver_tolerance: float = 1e-6
    cap_rim_radius: float = 0.072
    cap_length: float = 0.09
    cap_around: int = 20
    cap_body_rings: int = 4
    cap_crown_rings: int = 3
    cap_mass: float = 0.06
    cap_young: float = 2.0e4
    cap_poisson: float = 0.3
    cap_thickness: float = 2.0e-3
    cap_damping: float = 2.0e-3
    cap_radius: float = 0.003
    friction: float = 0.8
    pinch_angle: float = math.radians(36.0)
    slip_force: float = 5.0
    force_filter: float = 0.02
    path_duration: float = 2.5
    trajectory_samples: int = 100
    delta: float = 0.01
    neck_radius: float = 0.045
    preroll_time: float = 1.8
    settle_time: float = 1.2
    disturb_accel: float = 2.0
    disturb_time: float = 0.4
    after_time: float = 0.6
    rest_speed: float = 0.03
    on_head_coverage: float = 0.8
    perfect_rim_spread: float = 0.012
    perfect_coverage: float = 0.9
    perfect_rim_height: float = 0.35

    def __post_init__(self) -> None:
        positive = (
            "timestep",
            "solver_tolerance",
            "cap_rim_radius",
            "cap_length",
            "cap_mass",
            "cap_young",
            "cap_thickness",
            "cap_radius",
            "friction",
            "pinch_angle",
            "slip_force",
            "force_filter",
            "path_duration",
            "neck_radius",
            "preroll_time",
            "settle_time",
            "rest_speed",
            "perfect_rim_spread",
        )
        non_negative = (
            "cap_damping",
            "delta",
            "disturb_accel",
            "disturb_time",
            "after_time",
            "perfect_coverage",
            "perfect_rim_height",
            "on_head_coverage",
        )
        for name in positive + non_negative:
            value = getattr(self, name)
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise KnitcapError(f"cloth parameter {name} must be a finite number, got {value!r}")
            if name in positive and value <= 0:
                raise KnitcapError(f"cloth parameter {name} must be > 0, got {value}")
            if value < 0:
                raise KnitcapError(f"cloth parameter {name} must be >= 0, got {value}")
        ints = {
            "solver_iterations": 1,
            "cap_around": 8,
            "cap_body_rings": 2,
            "cap_crown_rings": 1,
            "trajectory_samples": 2,
        }
        for name, low in ints.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise KnitcapError(f"cloth parameter {name} must be an integer >= {low}, got {value!r}")
        if self.timestep > 0.02:
            raise KnitcapError(f"timestep {self.timestep} s is too coarse for the cloth (at most 0.02 s)")
        if not 0.0 <= self.cap_poisson < 0.5:
            raise KnitcapError(f"cap_poisson must lie in [0, 0.5), got {self.cap_poisson}")
        if self.pinch_angle >= math.pi / 2:
            raise KnitcapError(f"pinch_angle must be below pi/2 rad, got {self.pinch_angle}")
        for name in ("perfect_coverage", "on_head_coverage"):
            if getattr(self, name) > 1:
                raise KnitcapError(f"{name} is a fraction in [0, 1], got {getattr(self, name)}")
        if self.cap_radius * 4 > 2 * math.pi * self.cap_rim_radius / self.cap_around:
            raise KnitcapError("cap_radius is too large for the cap's mesh spacing")

    @property
    def rim_circumference(self) -> float:
        return 2.0 * math.pi * self.cap_rim_radius

    def with_changes(self, **changes: Any) -> ClothParams:
        """A copy with some fields changed (validated again); unknown names are an error."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise KnitcapError(f"unknown cloth parameter(s): {', '.join(unknown)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["schema"] = PARAMS_SCHEMA
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ClothParams:
        data = dict(data)
        schema = data.pop("schema", PARAMS_SCHEMA)
        if schema != PARAMS_SCHEMA:
            raise KnitcapError(f"cloth parameters: schema is {schema!r}, expected {PARAMS_SCHEMA!r}")
        return cls().with_changes(**data)
