"""The failure-structure model: what one session's real rollouts say about where paths fail.

The rules (module docstring of :mod:`knitcap.learn.surrogates.failure`): failure records with
their windows, the attribution of a record (``local`` or ``window``), the safe envelope, label
noise, and the predicted theta_fail and f of a candidate. :meth:`FailureModel.lower_bounds` is
the height an injected path must keep; the linear programme that finds the lowest such path is
in :mod:`knitcap.learn.surrogates.failure_lp`.

The model is a deterministic function of the sequence of rollouts it was given
(:meth:`FailureModel.add`), so its state is that sequence (:meth:`FailureModel.records`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.learn.config import FailureSettings
from knitcap.learn.surrogates.failure_records import FAILED, PERFECT, SUCCESSFUL, RolloutRecords
from knitcap.outcome import C_CONTACT, R_PERFECT, R_SUCCESSFUL
from knitcap.policy.spline import PHI_MAX, THETA_MAX

FloatArray = NDArray[np.float64]
_END = THETA_MAX - 1e-9


class FailureModel(RolloutRecords):
    """The prediction rules of the module docstring on one session's real rollouts."""

    def __init__(
        self, n_controls: int, settings: FailureSettings | None = None, c_contact: float = C_CONTACT
    ) -> None:
        self._start(n_controls, settings, c_contact)
        p = self.params
        self.lo: list[int] = []  # window [lo, hi] (grid indices) of each early failure, else -1
        self.hi: list[int] = []
        self.safe_until: list[int] = []  # grid points [0, safe_until) known safe from this rollout
        self.dropped: list[bool] = []
        self.envelope = np.full(p.grid, np.inf)  # the lowest safe height (inf = unknown)

    # -- data ---------------------------------------------------------------------------------------
    def add(self, x: ArrayLike, label: str | int, theta_fail: float | None, f: float) -> None:
        """Learn from one real rollout (``label`` "failed"/"successful"/"perfect" or 0/1/2)."""
        code, xv = self._checked(x, label, theta_fail)
        path = self.path(xv)[0]
        g = self.params.window
        early = code == FAILED and theta_fail is not None and float(theta_fail) < _END
        t = float(theta_fail) if code == FAILED else THETA_MAX
        if early:
            lo = max(0, math.floor((t - g) / self.dtheta + 1e-9))
            hi = min(self.params.grid - 1, math.ceil(t / self.dtheta - 1e-9))
            safe = lo
        else:
            lo = hi = -1
            # a failure at the end may be a late entry whose delay was cut at pi: with g > 0 its
            # last stretch [pi - g, pi] is not known safe
            late = code == FAILED and g > 0
            safe = max(0, math.floor((THETA_MAX - g) / self.dtheta + 1e-9)) if late else self.params.grid
        self._append(xv, path, code, theta_fail, f)
        self.lo.append(lo)
        self.hi.append(hi)
        self.safe_until.append(safe)
        self.dropped.append(False)
        if safe:
            np.minimum(self.envelope[:safe], path[:safe], out=self.envelope[:safe])
        self._prune(len(self.f) - 1)

    def _contradicts(self, safe_rec: int, fail_rec: int) -> bool:
        lo, hi = self.lo[fail_rec], self.hi[fail_rec]
        if self.safe_until[safe_rec] <= hi or safe_rec == fail_rec:
            return False
        return bool(np.all(self.paths[safe_rec][lo : hi + 1] <= self.paths[fail_rec][lo : hi + 1]))

    def _prune(self, new: int) -> None:
        """Drop failure records that safe data contradict (label noise): with ``local``
        attribution, a record whose failed path nowhere in its window lies below the safe
        envelope; with ``window``, a record with one safe path at or below it over the window."""
        if self.params.attribution == "local":
            for i in self.active_failures():
                if not self.effective(i).any():
                    self.dropped[i] = True
            return
        if self.lo[new] >= 0:  # a new failure record: is it contradicted already?
            if any(self._contradicts(s, new) for s in range(self.size - 1)):
                self.dropped[new] = True
        for i in self.active_failures():
            if i != new and self._contradicts(new, i):
                self.dropped[i] = True

    def effective(self, i: int) -> NDArray[np.bool_]:
        """The part of record i's window where it binds: with ``local`` attribution where the
        failed path was below the safe envelope (elsewhere a path at least as low was safe, so
        the cause cannot lie there); with ``window`` the whole window."""
        lo, hi = self.lo[i], self.hi[i]
        if self.params.attribution == "window":
            return np.ones(hi + 1 - lo, dtype=bool)
        return self.paths[i][lo : hi + 1] < self.envelope[lo : hi + 1]

    def active_failures(self) -> list[int]:
        """Indices of the early-failure records in use (not dropped as contradicted)."""
        return [i for i in range(self.size) if self.lo[i] >= 0 and not self.dropped[i]]

    # -- prediction ---------------------------------------------------------------------------------
    def predict_theta_fail(self, controls: ArrayLike) -> FloatArray:
        """The predicted theta_fail of each candidate (rows of ``controls``); NaN where no rule
        predicts a failure."""
        q = self.path(controls)
        m = q.shape[0]
        pred = np.full(m, np.inf)
        p = self.params
        for i in self.active_failures():
            lo, hi = self.lo[i], self.hi[i]
            eff = self.effective(i)
            dominated = np.all((q[:, lo : hi + 1] <= self.paths[i][lo : hi + 1] + p.margin) | ~eff, axis=1)
            np.minimum(pred, np.where(dominated, self.theta_fail[i], np.inf), out=pred)
        env = self.filled_envelope()
        if env is not None:
            below = q < env - p.trust
            first = np.argmax(below, axis=1)
            hit = below[np.arange(m), first]
            np.minimum(pred, np.where(hit, self.theta[first], np.inf), out=pred)
        return np.where(np.isfinite(pred), pred, np.nan)

    def predict(self, controls: ArrayLike) -> FloatArray:
        """Predicted f of eqs. (5), (6) for each candidate (module docstring)."""
        c = np.atleast_2d(np.asarray(controls, dtype=float))
        q = self.path(c)
        cc = self.c_contact
        tf = self.predict_theta_fail(c)
        failing = ~np.isnan(tf)
        f = cc * q.mean(axis=1) - (1.0 - cc) * np.where(failing, tf, THETA_MAX)
        wins = [i for i in range(self.size) if self.label[i] != FAILED]
        if wins:
            xs = np.stack([self.x[i] for i in wins])
            d = np.sqrt(((c[:, None, :] - xs[None, :, :]) ** 2).sum(axis=2))
            nearest = np.argmin(d, axis=1)
            close = (d[np.arange(c.shape[0]), nearest] <= self.params.success_radius) & ~failing
            f = np.where(close, np.asarray([self.f[i] for i in wins])[nearest], f)
        return f

    def filled_envelope(self) -> FloatArray | None:
        """The safe envelope with its unknown stretch (known safe parts are prefixes [0, a), so
        only a tail can be unknown) held at the last known height; None before anything is
        known safe."""
        known = np.isfinite(self.envelope)
        if not known.any():
            return None
        if known.all():
            return self.envelope.copy()
        idx = np.arange(self.envelope.size)
        return np.interp(idx, idx[known], self.envelope[known])

    def lower_bounds(
        self, margin: float | None = None, trust: float | None = None, skip: int = -1
    ) -> FloatArray:
        """The height the injected path must keep at each grid theta: the failure limits (each
        record's failed path over the part of its window where it binds, :meth:`effective`) plus
        the margin, and the envelope minus the trust distance (-inf where neither applies);
        record ``skip`` is left out."""
        m = self.params.margin if margin is None else float(margin)
        d = self.params.trust if trust is None else float(trust)
        env = self.filled_envelope()
        lb = np.full(self.envelope.size, -np.inf) if env is None else env - d
        for i in self.active_failures():
            if i == skip:
                continue
            lo, hi = self.lo[i], self.hi[i]
            limit = np.where(self.effective(i), self.paths[i][lo : hi + 1] + m, -np.inf)
            np.maximum(lb[lo : hi + 1], limit, out=lb[lo : hi + 1])
        return np.minimum(lb, PHI_MAX)

    def most_binding(self) -> int:
        """The failure record that lifts the injection's bound most above the envelope's own
        (envelope minus trust distance); -1 when none does."""
        env = self.filled_envelope()
        if env is None:
            return -1
        best, idx = 0.0, -1
        for i in self.active_failures():
            lo, hi = self.lo[i], self.hi[i]
            eff = self.effective(i)
            if not eff.any():
                continue
            excess = self.paths[i][lo : hi + 1] + self.params.margin - (env[lo : hi + 1] - self.params.trust)
            v = float(np.max(excess[eff]))
            if v > best:
                best, idx = v, i
        return idx


def outcome_from_f(path_mean: float, f: float, c_contact: float = C_CONTACT) -> tuple[int, float | None]:
    """(label code, theta_fail) recovered from f by eqs. (5), (6): f = -10 or -20 is a success,
    otherwise theta_fail = (c_contact * phi_mean - f) / (1 - c_contact), clipped to [0, pi]."""
    if math.isclose(f, -R_PERFECT):
        return PERFECT, None
    if math.isclose(f, -R_SUCCESSFUL):
        return SUCCESSFUL, None
    if c_contact >= 1.0:
        raise KnitcapError("with c_contact = 1 theta_fail cannot be recovered from f; pass the outcomes")
    t = (c_contact * path_mean - f) / (1.0 - c_contact)
    t = min(max(t, 0.0), THETA_MAX)
    return FAILED, (THETA_MAX if t >= THETA_MAX - 1e-6 else t)
