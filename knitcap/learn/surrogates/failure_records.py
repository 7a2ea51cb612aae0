"""What both failure-structure models keep of a session: its real rollouts, in order, and the
theta grid their paths live on.

A model's whole state is the list of rollouts it was given (controls, label, theta_fail, f); its
rules are recomputed from them. :class:`RolloutRecords` gives both models
(:class:`~knitcap.learn.surrogates.failure_model.FailureModel`, issue 9's rules, and
:class:`~knitcap.learn.surrogates.failure_evidence.EvidenceModel`, the delay attribution) the
same grid (the B-spline path phi(theta) of eq. (7) sampled on ``settings.grid`` points), the same
checks of a new rollout and the same explicit state: :meth:`records` to store, :meth:`replay` to
rebuild after a resume.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.learn.config import FailureSettings
from knitcap.outcome import C_CONTACT
from knitcap.policy.spline import DEGREE, PHI_MAX, THETA_MAX, grid_design_matrix

FloatArray = NDArray[np.float64]

FAILED, SUCCESSFUL, PERFECT = 0, 1, 2
"""The label codes the models store (``Outcome`` labels failed / successful / perfect)."""


class RolloutRecords:
    """The base of both models: the grid, the rollouts' lists, their checks and their state. A
    model calls :meth:`_start` first in its ``__init__`` and defines ``add(x, label, theta_fail, f)``
    (starting with :meth:`_checked`)."""

    def _start(self, n_controls: int, settings: FailureSettings | None, c_contact: float = C_CONTACT) -> None:
        if int(n_controls) != n_controls or n_controls < DEGREE + 1:
            raise KnitcapError(f"a cubic B-spline needs N >= 4 control points, got {n_controls}")
        self.params = p = settings if settings is not None else FailureSettings()
        self.c_contact = float(c_contact)
        self.n = int(n_controls)
        self.basis = np.array(grid_design_matrix(self.n, p.grid))
        self.theta = np.linspace(0.0, THETA_MAX, p.grid)
        self.dtheta = THETA_MAX / (p.grid - 1)
        self.x: list[FloatArray] = []
        self.paths: list[FloatArray] = []
        self.label: list[int] = []
        self.theta_fail: list[float] = []
        self.f: list[float] = []

    @property
    def size(self) -> int:
        """The rollouts given so far."""
        return len(self.f)

    def path(self, controls: ArrayLike) -> FloatArray:
        """phi on the learner's grid for each row of ``controls`` (m x N -> m x grid)."""
        c = np.atleast_2d(np.asarray(controls, dtype=float))
        return np.clip(c @ self.basis.T, 0.0, PHI_MAX)

    def _checked(self, x: ArrayLike, label: str | int, theta_fail: float | None) -> tuple[int, FloatArray]:
        """A new rollout's label code (``label`` "failed"/"successful"/"perfect" or 0/1/2) and its
        controls as a vector; a one-line error for an unknown label, a failure without theta_fail
        or the wrong number of control points."""
        code = {"failed": FAILED, "successful": SUCCESSFUL, "perfect": PERFECT}.get(label, label)  # type: ignore[call-overload]
        if code not in (FAILED, SUCCESSFUL, PERFECT):
            raise KnitcapError(f"unknown outcome label {label!r}")
        if code == FAILED and theta_fail is None:
            raise KnitcapError("a failed rollout needs theta_fail")
        xv = np.array(x, dtype=float).reshape(-1)
        if xv.size != self.n:
            raise KnitcapError(f"expected {self.n} control points, got {xv.size}")
        return int(code), xv

    def _append(
        self, xv: FloatArray, path: FloatArray, code: int, theta_fail: float | None, f: float
    ) -> None:
        self.x.append(xv)
        self.paths.append(path)
        self.label.append(code)
        self.theta_fail.append(float(theta_fail) if code == FAILED and theta_fail is not None else math.nan)
        self.f.append(float(f))

    def records(self) -> dict[str, Any]:
        """The rollouts the model was given, in order (its whole state)."""
        return {
            "x": np.stack(self.x) if self.x else np.zeros((0, self.n)),
            "label": np.asarray(self.label, dtype=np.int8),
            "theta_fail": np.asarray(self.theta_fail, dtype=float),
            "f": np.asarray(self.f, dtype=float),
        }

    def replay(self, records: dict[str, Any]) -> None:
        """Add the rollouts of :meth:`records` again, in order (the model must be empty)."""
        if self.size:
            raise KnitcapError("replay needs an empty failure model")
        for x, code, tf, f in zip(
            records["x"], records["label"], records["theta_fail"], records["f"], strict=True
        ):
            self.add(x, int(code), None if int(code) != FAILED else float(tf), float(f))
