"""What the eye-uncovering motion did and measured."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.outcome import Outcome

FloatArray = NDArray[np.float64]
UInt8Array = NDArray[np.uint8]


@dataclass(frozen=True)
class UncoverResult:
    """The motion's result (:mod:`knitcap.worlds.cloth.uncover`).

    ``performed`` is False when there was nothing to do (``reason`` says why: the cap not on the
    head, or no fabric on the symmetry plane at the face side); the coverages are then all that of
    the final state. ``covered_before`` and ``covered_after`` are the eye coverage before and after
    the motion (after it settled, before the nod: the motion's own effect), ``covered_after_nod``
    at the end. ``grasp_point`` is in the world frame. ``pulled`` is how far (m) the finger moved
    while it held the fabric; ``slipped`` whether the fabric slipped out of it; ``on_head_after``
    and ``crown_coverage_after`` are the cloth world's on-the-head measures at the end (after the
    nod: the cap sits firmly). ``success`` is the issue's criterion: performed, the cap still on
    the head after the nod, and at most ``threshold`` of the eyes covered after the motion.
    ``frames`` are rendered frames (empty unless asked for)."""

    performed: bool
    reason: str
    covered_before: float
    covered_after: float
    eyes_uncovered: bool
    grasp_point: FloatArray | None
    grasp_vertex: int | None
    pulled: float
    slipped: bool
    peak_force: float
    on_head_after: bool
    crown_coverage_after: float
    sim_time: float
    wall_time: float
    outcome: Outcome | None = None
    frames: tuple[UInt8Array, ...] = ()
    covered_after_nod: float | None = None

    @property
    def success(self) -> bool:
        """Performed, the cap still on the head afterwards and the eyes uncovered."""
        return bool(self.performed and self.on_head_after and self.eyes_uncovered)

    def details(self) -> dict[str, Any]:
        """The keys to add to a cloth :class:`~knitcap.outcome.Outcome`'s details (full precision)."""
        return {
            "uncover_performed": self.performed,
            "uncover_success": self.success,
            "eye_coverage_before": self.covered_before,
            "eye_coverage_after": self.covered_after,
            "eye_coverage_after_nod": self.covered_after_nod,
            "eyes_uncovered": self.eyes_uncovered,
            "uncover_grasp": None if self.grasp_point is None else [float(x) for x in self.grasp_point],
            "uncover_pulled": self.pulled,
            "uncover_slipped": self.slipped,
            "uncover_peak_force": self.peak_force,
            "on_head_after_uncover": self.on_head_after,
            "crown_coverage_after_uncover": self.crown_coverage_after,
        }

    def to_dict(self) -> dict[str, Any]:
        data = self.details()
        data.update(
            reason=self.reason,
            grasp_vertex=self.grasp_vertex,
            sim_time=self.sim_time,
            wall_time=self.wall_time,
        )
        if self.outcome is not None:
            data["outcome"] = self.outcome.to_dict()
        return data

    def with_outcome(self) -> Outcome | None:
        """The rollout's outcome with :meth:`details` added (None when there was no outcome)."""
        if self.outcome is None:
            return None
        return replace(self.outcome, details={**self.outcome.details, **self.details()})


def not_performed(reason: str, covered: float, threshold: float, measures: dict[str, Any]) -> UncoverResult:
    """The result when there is nothing to uncover from (``reason``)."""
    return UncoverResult(
        performed=False,
        reason=reason,
        covered_before=covered,
        covered_after=covered,
        covered_after_nod=covered,
        eyes_uncovered=covered <= threshold,
        grasp_point=None,
        grasp_vertex=None,
        pulled=0.0,
        slipped=False,
        peak_force=0.0,
        on_head_after=bool(measures["on_head"]),
        crown_coverage_after=float(measures["crown_coverage"]),
        sim_time=0.0,
        wall_time=0.0,
    )


__all__ = ["UncoverResult", "not_performed"]
