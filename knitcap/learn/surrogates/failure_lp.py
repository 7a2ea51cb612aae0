"""The lowest safe path of the failure-structure learner: a linear programme over the control points.

The path is linear in the control points (phi = B @ P on the model's grid, §IV), so finding a
path above the model's lower bounds lb is a linear programme (HiGHS, ``scipy.optimize.linprog``),
with one of three objectives:

* ``mean`` (issue 9): the least phi_mean: minimise mean(B) @ P subject to B @ P >= lb;
* ``hug``: the path that keeps closest to the bounds, in the worst case: minimise t + a small
  share (:data:`HUG_MEAN`) of phi_mean subject to lb <= B @ P <= lb + t. A path that follows the
  edge below the success region from close above stays inside a band above that edge of any
  width it can fit, where the least-mean path may bulge up between the points it touches.
* ``band``: as ``hug``, but the worst case is taken against reference heights r >= lb (the
  model's ``bounds``): lb <= B @ P <= r + t. The evidence model's r is the bound where a failure
  record lifts it, the safe envelope E where only the trust distance does; with ``hug`` those
  loose rows (lb = E - trust, far below any edge the model knows) set t, and the path is free to
  rise t above the tight bounds elsewhere, over the top of a narrow success region.

Both keep 0 <= P <= pi/2; rows where lb = -inf are left out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

from knitcap.policy.spline import PHI_MAX

FloatArray = NDArray[np.float64]


HUG_MEAN = 0.05
"""The weight of phi_mean beside the worst-case distance t in the ``hug`` objective."""


def lowest_safe_path(
    model: Any,
    margin: float | None = None,
    trust: float | None = None,
    skip: int = -1,
    objective: str = "mean",
) -> FloatArray | None:
    """The control points in [0, pi/2] of the path that keeps the model's ``lower_bounds``
    (record ``skip`` left out) with the ``objective`` of the module docstring; None before
    anything is known."""
    if objective == "band":
        lb, ref = model.bounds(margin, trust, skip)
    else:
        lb = model.lower_bounds(margin, trust, skip)
        ref = lb
    rows = np.isfinite(lb)
    if not rows.any():
        return None
    b = model.basis
    if objective in ("hug", "band"):
        br = b[rows]
        m = br.shape[0]
        res = linprog(
            np.r_[HUG_MEAN * b.mean(axis=0), 1.0],
            A_ub=np.block([[-br, np.zeros((m, 1))], [br, -np.ones((m, 1))]]),
            b_ub=np.r_[-lb[rows], ref[rows]],
            bounds=[(0.0, PHI_MAX)] * model.n + [(0.0, None)],
            method="highs",
        )
        if not res.success:  # pragma: no cover - x = pi/2, t = pi/2 is always feasible
            return None
        return np.clip(np.asarray(res.x[: model.n], dtype=float), 0.0, PHI_MAX)
    res = linprog(
        b.mean(axis=0),
        A_ub=-b[rows],
        b_ub=-lb[rows],
        bounds=[(0.0, PHI_MAX)] * model.n,
        method="highs",
    )
    if not res.success:  # pragma: no cover - x = pi/2 everywhere is always feasible
        return None
    return np.clip(np.asarray(res.x, dtype=float), 0.0, PHI_MAX)
