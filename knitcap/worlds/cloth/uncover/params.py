"""The eye-uncovering motion's parameters (paper §VIII): the pull and the coverage test."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class UncoverParams:
    """The eye-uncovering motion of §VIII: the pull line's ``angle`` (rad, elevation above the head's
    horizontal uv-plane, towards -v; negative = downwards) and ``length`` (m), the finger's mean
    ``speed`` (m/s); the pinch held ``hold_time`` s before and after the pull; a slip of the fabric
    out of the finger at ``slip_force`` N (filtered over ``force_filter`` s); settling up to
    ``settle_time`` s; then, with ``nod`` (default), the world's disturbance (the head nods) and its
    settling, so that a cap that is on afterwards sits firmly. The coverage test: ``cover_gap`` (m
    above the head surface along its normal), ``cover_below`` (m below it), ``points_per_eye`` (the
    eye region's grid is about that many points an eye); ``threshold``: the eyes count as uncovered
    when at most this fraction of the eye region is covered afterwards (issue 15: 0.1).

    The default pull (horizontal, 8 cm, 5 cm/s) is the one ``knitcap study cloth-uncover`` chose:
    the highest success rate over 20 trials that needed it, of 27 pulls (angles 0, 20, 40 degrees;
    lengths 4, 6, 8 cm; speeds 0.05, 0.1, 0.2 m/s; docs/results/cloth-uncover)."""

    angle: float = 0.0
    length: float = 0.08
    speed: float = 0.05
    hold_time: float = 0.1
    slip_force: float = 10.0
    force_filter: float = 0.02
    settle_time: float = 1.0
    nod: bool = True
    cover_gap: float = 0.02
    cover_below: float = 0.003
    points_per_eye: int = 60
    threshold: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "points_per_eye":
                if not isinstance(value, int) or isinstance(value, bool) or value < 4:
                    raise KnitcapError(
                        f"uncover parameter points_per_eye must be an integer >= 4, got {value!r}"
                    )
                continue
            if f.name == "nod":
                if not isinstance(value, bool):
                    raise KnitcapError(f"uncover parameter nod must be true or false, got {value!r}")
                continue
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise KnitcapError(f"uncover parameter {f.name} must be a finite number, got {value!r}")
        if not -math.pi / 2 < self.angle <= math.pi / 2:
            raise KnitcapError(f"uncover angle must lie in (-pi/2, pi/2] rad, got {self.angle}")
        if not 0.0 < self.length <= 0.3:
            raise KnitcapError(f"uncover length must lie in (0, 0.3] m, got {self.length}")
        if not 0.0 < self.speed <= 2.0:
            raise KnitcapError(f"uncover speed must lie in (0, 2] m/s, got {self.speed}")
        for name in ("slip_force", "force_filter", "settle_time", "cover_gap"):
            if getattr(self, name) <= 0:
                raise KnitcapError(f"uncover parameter {name} must be > 0, got {getattr(self, name)}")
        for name in ("hold_time", "cover_below"):
            if getattr(self, name) < 0:
                raise KnitcapError(f"uncover parameter {name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.threshold <= 1.0:
            raise KnitcapError(f"uncover threshold is a fraction in [0, 1], got {self.threshold}")

    def with_changes(self, **changes: Any) -> UncoverParams:
        """A copy with some fields changed (validated again); unknown names are an error."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise KnitcapError(f"unknown uncover parameter(s): {', '.join(unknown)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def direction(self, ellipsoid: Ellipsoid) -> FloatArray:
        """The pull direction in the world: (0, -cos angle, sin angle) in ``ellipsoid``'s frame."""
        local = np.array([0.0, -math.cos(self.angle), math.sin(self.angle)])
        return np.asarray(ellipsoid.head2world, float) @ local
