"""The evidence model of the failure-structure learner with delay attribution (beyond the paper).

What one session's real rollouts say about where paths fail, under the monotone prior of §VI (a
lower path makes more contact; too much contact makes the cap slip out), when the failures are
reported late by an unknown delay and some labels lie. Angles in radians, on the learner's grid
of ``grid`` evenly spaced theta. The model is recomputed from its records (:meth:`refresh`), so
its state is the sequence of rollouts it was given.

**Claims.** Each rollout makes claims about the lower edge L of the success region:

* a *safe claim* on a prefix of its path (L <= the path there): a success over the whole path; a
  failure at the release (theta_fail = pi) before pi - the ``mass`` quantile of the delay (a late
  entry whose delay ran past pi also reports pi); an early failure before theta_fail - that
  quantile;
* a *failure claim* of an early failure (theta_fail < pi): the path went below L somewhere before
  theta_fail, most likely about one delay earlier.

**Credibility.** A label may lie (an operator's mistake, a sensor's). Safe claims of failures are
*anchors*: under label noise that turns a success into a failure at a random angle (and a failure
into a success) a reported failure at pi is always a real failure, and a prefix before a reported
failure is safe either way. A failure claim is refuted by the anchors where its path is nowhere
in its window below the anchors' envelope. A success and a failure claim *conflict* when the
success's path lies at or below the failed path over the part of the failure's window the anchors
leave open (both cannot be true), and so do a success and any failure of the same path (within
``copy_tol``, sup norm): repeated rollouts of one path vote. Conflicts are resolved greedily: the
claim with the most conflicts is set aside, a success before a failure on a tie (early in a
session most rollouts fail, so a reported success is the likelier lie), the later record before
the earlier one. What remains is consistent.

**Envelope.** E(theta), the lowest height of the credible safe claims; where nothing is known
safe (a last stretch) it is filled by :meth:`filled` as ``tail`` says: ``hold``, held at the last
known height; ``release``, at the lowest height of the failures at the release over that stretch,
up to pi - the ``tail_mass`` quantile of the delay (held beyond). Those are *weak* claims: a
failure at the release went below the edge there only if it entered late, and otherwise was too
high somewhere, so a path no higher over that stretch is the likelier way into the success
region; closer to pi than the delay's ``tail_mass`` quantile, a path below the edge mostly
reports at the release, and the claim is not made. Weak claims shape the trust distance and the
bounds' cap, never the causes, so where one was wrong (a late entry) the failures it leads to
bind as usual; with them, no record's bound rises above the filled E (in the unknown stretch a
failed path may lie above a weak claim, and halfway from it to E would be above E).

**Attribution.** The delay posterior (:class:`~.failure_delay.DelayPosterior`) is updated from the
credible failure records (each record's delay bound against the robust envelope of the successes
and the failures at the release), and each credible early failure's *cause* is distributed over
the angles before theta_fail where its path was below E, with the weight of the predictive delay
density at theta_fail - theta; the record *binds* on the smallest set of those angles holding
``mass`` of the weight. A record whose path lies nowhere in its window below E is set aside
(contradicted by a path at least as low that was safe). The window is theta_fail minus the
``mass`` quantile of the delay.

**Predictions.** A candidate is predicted to fail at a record's theta_fail when its path lies at or
below the failed path + ``margin`` at every angle of the record's cause, and where it first goes
more than the trust distance below E; otherwise it fails at the release, unless it lies within
``success_radius`` (control space) of a credible success, when it gets that success's f.
:meth:`lower_bounds` is the height an injected path must keep (E - trust, and each record's failed
path + margin where it binds, but at most the share ``bound_share`` of the way from the failed
path up to E: where a failed path and a safe one are close, the edge between them is searched by
bisection), for :mod:`.failure_lp`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.learn.config import FailureSettings
from knitcap.learn.surrogates.failure_delay import DelayPosterior
from knitcap.learn.surrogates.failure_records import FAILED, RolloutRecords
from knitcap.outcome import C_CONTACT
from knitcap.policy.spline import PHI_MAX, THETA_MAX

FloatArray = NDArray[np.float64]
_END = THETA_MAX - 1e-9
_LATE_ROBUST = 0.6
"""rad: the robust envelope of the delay bounds uses failures at the release before pi - this."""
_WINDOW_MIN = 0.05
"""rad: the shortest window and late stretch, whatever the delay posterior says."""
_ROUNDS = 2
"""Rounds of (claims -> delay posterior) before the final claims (they depend on each other)."""


class EvidenceModel(RolloutRecords):
    """The rules of the module docstring on one session's real rollouts."""

    def __init__(
        self, n_controls: int, settings: FailureSettings | None = None, c_contact: float = C_CONTACT
    ) -> None:
        self._start(n_controls, settings, c_contact)
        p = self.params
        self.delay = DelayPosterior(p.delay_max, p.outlier)
        self._dirty = True
        self._empty_state()

    def _empty_state(self) -> None:
        g = self.params.grid
        self.envelope = np.full(g, np.inf)
        self.weak = np.full(g, np.inf)
        self.credible = np.zeros(0, dtype=bool)
        self.lo = np.zeros(0, dtype=int)
        self.hi = np.zeros(0, dtype=int)
        self.cause: dict[int, tuple[NDArray[np.intp], FloatArray, NDArray[np.bool_]]] = {}

    # -- data ---------------------------------------------------------------------------------------
    def add(self, x: ArrayLike, label: str | int, theta_fail: float | None, f: float) -> None:
        """Learn from one real rollout (``label`` "failed"/"successful"/"perfect" or 0/1/2)."""
        code, xv = self._checked(x, label, theta_fail)
        self._append(xv, self.path(xv)[0], code, theta_fail, f)
        self._dirty = True

    # -- the claims -----------------------------------------------------------------------------------
    def refresh(self) -> None:
        """Recompute credibility, envelope, delay posterior and causes from the records."""
        if not self._dirty:
            return
        self._dirty = False
        if not self.size:
            self._empty_state()
            return
        for _ in range(_ROUNDS):
            self._claims()
            self.delay.update(self._delay_bounds())
        self._claims()

    def window(self) -> float:
        """How far before theta_fail a record's window reaches: the ``mass`` quantile of the delay."""
        return max(_WINDOW_MIN, self.delay.quantile(self.params.mass))

    def _claims(self) -> None:
        p = self.params
        grid = p.grid
        paths = np.asarray(self.paths)
        label = np.asarray(self.label)
        tf = np.asarray(self.theta_fail)
        m = paths.shape[0]
        g = self.window()
        early = (label == FAILED) & (tf < _END)
        success = label != FAILED
        lo = np.full(m, -1)
        hi = np.full(m, -1)
        span = np.zeros(m, dtype=int)
        for i in range(m):
            if early[i]:
                lo[i] = max(0, math.floor((tf[i] - g) / self.dtheta + 1e-9))
                hi[i] = min(grid - 1, math.ceil(tf[i] / self.dtheta - 1e-9))
                span[i] = lo[i]
            elif label[i] == FAILED:
                span[i] = max(0, math.floor((THETA_MAX - g) / self.dtheta + 1e-9))
            else:
                span[i] = grid
        anchors = np.full(grid, np.inf)
        for i in np.nonzero(~success & (span > 0))[0]:
            np.minimum(anchors[: span[i]], paths[i, : span[i]], out=anchors[: span[i]])
        credible = np.ones(m, dtype=bool)
        open_part: dict[int, NDArray[np.intp]] = {}
        for j in np.nonzero(early)[0]:
            w = np.arange(lo[j], hi[j] + 1)
            part = w[paths[j, w] < anchors[w]]
            if part.size == 0:
                credible[j] = False
            else:
                open_part[int(j)] = part
        self._resolve(paths, success, credible, open_part)
        env = anchors.copy()
        for s in np.nonzero(success & credible)[0]:
            np.minimum(env, paths[s], out=env)
        for j in np.nonzero(early & credible)[0]:
            w = slice(lo[j], hi[j] + 1)
            if not np.any(paths[j, w] < env[w]):
                credible[j] = False
        weak = np.full(grid, np.inf)
        cut = max(
            0,
            math.floor((THETA_MAX - max(_WINDOW_MIN, self.delay.quantile(p.tail_mass))) / self.dtheta + 1e-9),
        )
        for i in np.nonzero(~success & ~early & (span < cut))[0]:
            np.minimum(weak[span[i] : cut], paths[i, span[i] : cut], out=weak[span[i] : cut])
        self.weak = weak
        self.envelope, self.credible, self.lo, self.hi = env, credible, lo, hi
        self._early, self._success, self._paths = early, success, paths
        self.cause = {}
        for j in np.nonzero(early & credible)[0]:
            idx = np.arange(0, hi[j] + 1)
            sel = idx[paths[j, idx] < env[idx]]
            w = self.delay.pdf(np.maximum(tf[j] - self.theta[sel], 0.0))
            if not np.isfinite(w).all() or w.sum() <= 0:
                continue
            w = w / w.sum()
            order = np.argsort(-w, kind="stable")
            k = int(np.searchsorted(np.cumsum(w[order]), p.mass)) + 1
            binds = np.zeros(sel.size, dtype=bool)
            binds[order[:k]] = True
            self.cause[int(j)] = (sel, w, binds)

    def _resolve(
        self,
        paths: FloatArray,
        success: NDArray[np.bool_],
        credible: NDArray[np.bool_],
        open_part: dict[int, NDArray[np.intp]],
    ) -> None:
        """Set aside claims until no two credible ones conflict (module docstring)."""
        conflicts: dict[int, set[int]] = {}

        def link(a: int, b: int) -> None:
            conflicts.setdefault(a, set()).add(b)
            conflicts.setdefault(b, set()).add(a)

        wins = np.nonzero(success)[0]
        for j, part in open_part.items():
            for s in wins:
                if np.all(paths[s, part] <= paths[j, part] + 1e-9):
                    link(int(s), j)
        fails = np.nonzero(~success)[0]
        if fails.size:
            for s in wins:
                near = np.max(np.abs(paths[fails] - paths[s]), axis=1) <= self.params.copy_tol
                for j in fails[near]:
                    link(int(s), int(j))
        while True:
            degree = {k: len(v) for k, v in conflicts.items() if credible[k] and v}
            if not degree:
                return
            top = max(degree.values())
            tied = [k for k, v in degree.items() if v == top]
            pick = max(tied, key=lambda k: (bool(success[k]), k))
            credible[pick] = False
            for k in conflicts.pop(pick):
                conflicts[k].discard(pick)

    def _delay_bounds(self) -> list[float]:
        """Each credible early failure's delay bound against the robust envelope."""
        grid = self.params.grid
        robust = np.full(grid, np.inf)
        end = max(0, math.floor((THETA_MAX - _LATE_ROBUST) / self.dtheta + 1e-9))
        for i in range(self.size):
            if self._success[i] and self.credible[i]:
                np.minimum(robust, self._paths[i], out=robust)
            elif not self._success[i] and not self._early[i] and end:
                np.minimum(robust[:end], self._paths[i, :end], out=robust[:end])
        out = []
        for j in np.nonzero(self._early & self.credible)[0]:
            h = self.hi[j]
            below = np.nonzero(self._paths[j, : h + 1] < robust[: h + 1] - 1e-9)[0]
            if below.size:
                out.append(max(0.0, self.theta_fail[j] - float(self.theta[below[0]])))
        return out

    # -- what the strategy uses ----------------------------------------------------------------------
    def filled(self) -> FloatArray | None:
        """E with its unknown stretches filled as ``tail`` says (module docstring), else held at
        the nearest known height (None before anything is known safe)."""
        self.refresh()
        env = self.envelope
        known = np.isfinite(env)
        if self.params.tail == "release" and known.any():
            env = np.where(known, env, self.weak)
            known = np.isfinite(env)
        if not known.any():
            return None
        if known.all():
            return env.copy()
        idx = np.arange(env.size)
        return np.interp(idx, idx[known], env[known])

    def successes(self) -> list[int]:
        """The credible successes (record indices, oldest first)."""
        self.refresh()
        return [i for i in range(self.size) if self.label[i] != FAILED and self.credible[i]]

    def predict(self, controls: ArrayLike, trust: float | None = None) -> FloatArray:
        """Predicted f of eqs. (5), (6) for each candidate (module docstring)."""
        self.refresh()
        p = self.params
        d = p.trust if trust is None else float(trust)
        c = np.atleast_2d(np.asarray(controls, dtype=float))
        q = self.path(c)
        m = q.shape[0]
        pred = np.full(m, np.inf)
        for j, (sel, _w, _binds) in self.cause.items():
            dominated = np.all(q[:, sel] <= self._paths[j, sel] + p.margin, axis=1)
            np.minimum(pred, np.where(dominated, self.theta_fail[j], np.inf), out=pred)
        env = self.filled()
        if env is not None:
            below = q < env - d
            first = np.argmax(below, axis=1)
            hit = below[np.arange(m), first]
            np.minimum(pred, np.where(hit, self.theta[first], np.inf), out=pred)
        failing = np.isfinite(pred)
        cc = self.c_contact
        f = cc * q.mean(axis=1) - (1.0 - cc) * np.where(failing, pred, THETA_MAX)
        wins = self.successes()
        if wins:
            xs = np.stack([self.x[i] for i in wins])
            dist = np.sqrt(((c[:, None, :] - xs[None, :, :]) ** 2).sum(axis=2))
            near = np.argmin(dist, axis=1)
            close = (dist[np.arange(m), near] <= p.success_radius) & ~failing
            f = np.where(close, np.asarray([self.f[i] for i in wins])[near], f)
        return f

    def lower_bounds(
        self, margin: float | None = None, trust: float | None = None, skip: int = -1
    ) -> FloatArray:
        """The height an injected path must keep at each grid theta (module docstring; -inf where
        nothing applies); record ``skip`` is left out."""
        return self.bounds(margin, trust, skip)[0]

    def bounds(
        self, margin: float | None = None, trust: float | None = None, skip: int = -1
    ) -> tuple[FloatArray, FloatArray]:
        """(lower bounds, reference heights) at each grid theta: the lower bounds of
        :meth:`lower_bounds`, and the height the ``band`` objective of :mod:`.failure_lp` keeps
        close to: the bound where a failure record lifts it above E - trust, E elsewhere (where
        only the trust distance bounds a path from below, a path near E is the one known to be
        safe, not one near E - trust); record ``skip`` is left out."""
        self.refresh()
        m = self.params.margin if margin is None else float(margin)
        d = self.params.trust if trust is None else float(trust)
        env = self.filled()
        lb = np.full(self.params.grid, -np.inf) if env is None else env - d
        share = self.params.bound_share
        weak_cap = self.params.tail == "release"
        for j, (sel, _w, binds) in self.cause.items():
            if j == skip:
                continue
            idx = sel[binds]
            failed = self._paths[j, idx]
            limit = failed + m
            if env is not None:
                limit = np.minimum(limit, failed + share * (env[idx] - failed))
                if weak_cap:  # where E is a weak claim, a failed path above it does not lift E
                    limit = np.minimum(limit, env[idx])
            lb[idx] = np.maximum(lb[idx], limit)
        ref = lb.copy() if env is None else np.where(lb > env - d, lb, env)
        return np.minimum(lb, PHI_MAX), np.minimum(ref, PHI_MAX)

    def most_binding(self, trust: float | None = None) -> int:
        """The credible record that lifts the injection's bound most above the envelope's own
        (E - trust); -1 when none does."""
        env = self.filled()
        if env is None:
            return -1
        d = self.params.trust if trust is None else float(trust)
        best, pick = 0.0, -1
        for j, (sel, _w, binds) in self.cause.items():
            idx = sel[binds]
            if idx.size == 0:
                continue
            v = float(np.max(self._paths[j, idx] + self.params.margin - (env[idx] - d)))
            if v > best:
                best, pick = v, j
        return pick
