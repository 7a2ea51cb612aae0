"""How late a failure is reported: the delay model of the failure-structure learner (beyond the paper).

A failure is reported at theta_fail = theta_entry + d, where the path first went too low at
theta_entry and d >= 0 is the feedback delay (the toy draws d = |N(0, sigma^2)|, §VI; on a robot,
how late the operator or a sensor notices a slip). The learner does not know sigma; it keeps a
posterior over sigma on a grid (``size`` values evenly spaced in (0, ``sigma_max``], uniform
prior) given, for each failure record, an upper bound u on its delay: u = theta_fail - the first
angle where the failed path went below the *robust* safe envelope (the lowest height seen safe on
a path that succeeded or failed at the release). The entry lies at or after that angle, so u >= d,
with equality where the envelope meets the lower edge of the tube; treating u as the delay
over-estimates sigma, which makes the learner cautious, and the estimate tightens as the envelope
comes down to the edge. A share ``outlier`` of the records is allowed to be anything (a label that
lied, a failure for another reason): the likelihood of a record is
(1 - outlier) * halfnormal(u; sigma) + outlier / pi.

:meth:`DelayPosterior.quantile` and :meth:`DelayPosterior.pdf` are of the posterior predictive
delay (the half-normal mixed over the posterior).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erf

from knitcap.errors import KnitcapError
from knitcap.policy.spline import THETA_MAX

FloatArray = NDArray[np.float64]
_SQRT2 = math.sqrt(2.0)
_CDF_GRID = np.linspace(0.0, THETA_MAX, 1441)  # 1/8 degree


class DelayPosterior:
    """The posterior over sigma of the half-normal feedback delay (module docstring)."""

    def __init__(self, sigma_max: float = math.pi / 2, outlier: float = 0.1, size: int = 32) -> None:
        if not (math.isfinite(sigma_max) and sigma_max > 0):
            raise KnitcapError(f"sigma_max must be positive, got {sigma_max}")
        if not 0.0 <= outlier < 1.0:
            raise KnitcapError(f"the outlier share must lie in [0, 1), got {outlier}")
        self.sigma = np.linspace(sigma_max / size, sigma_max, int(size))
        self.outlier = float(outlier)
        self.weights = np.full(self.sigma.size, 1.0 / self.sigma.size)
        self._cdf = self.weights @ erf(_CDF_GRID[None, :] / (self.sigma[:, None] * _SQRT2))

    def update(self, bounds: Sequence[float] | ArrayLike) -> None:
        """The posterior given the delay bounds u of the records (the prior when there are none)."""
        u = np.asarray(bounds, dtype=float).reshape(-1)
        if u.size == 0:
            self.weights = np.full(self.sigma.size, 1.0 / self.sigma.size)
        else:
            s = self.sigma[:, None]
            log_hn = (
                math.log(math.sqrt(2.0 / math.pi)) - np.log(s) - 0.5 * (np.maximum(u, 0.0)[None, :] / s) ** 2
            )
            if self.outlier > 0:
                log_hn = np.logaddexp(math.log1p(-self.outlier) + log_hn, math.log(self.outlier / THETA_MAX))
            loglik = log_hn.sum(axis=1)
            w = np.exp(loglik - loglik.max())
            self.weights = w / w.sum()
        self._cdf = self.weights @ erf(_CDF_GRID[None, :] / (self.sigma[:, None] * _SQRT2))

    @property
    def mean_sigma(self) -> float:
        """The posterior mean of sigma."""
        return float(self.weights @ self.sigma)

    def pdf(self, d: ArrayLike) -> FloatArray:
        """The predictive density of the delay at ``d`` (>= 0; 0 below 0)."""
        x = np.asarray(d, dtype=float)
        s = self.sigma.reshape((-1,) + (1,) * x.ndim)
        dens = math.sqrt(2.0 / math.pi) / s * np.exp(-0.5 * (x[None, ...] / s) ** 2)
        out = np.tensordot(self.weights, dens, axes=1)
        return np.where(x >= 0, out, 0.0)

    def quantile(self, q: float) -> float:
        """The ``q`` quantile of the predictive delay (radians, at most pi)."""
        return float(np.interp(float(q), self._cdf, _CDF_GRID))

    def state(self) -> FloatArray:
        """The posterior weights (the whole state)."""
        return self.weights.copy()
