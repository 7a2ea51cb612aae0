"""A surrogate that learns from where a rollout failed (beyond the paper; issues 9 and 16).

The paper's kNN surrogate (§V) regresses f on the control points and ignores what every failed
rollout tells: *where* it failed. This learner uses only what a robot session also knows about
each real rollout (the control points, hence the path phi(theta); the label; theta_fail; phi_mean;
f) and one assumption about the task, the **monotone prior** of §VI: a lower path makes more
contact with the head, and too much contact makes the cap slip out.

Two sets of rules, chosen by ``failure_attribution`` (:class:`~knitcap.learn.config.FailureSettings`):

* ``delay`` (the default; issue 16): failures are reported late by a delay whose distribution the
  learner estimates, and labels may lie. The model (:mod:`.failure_evidence`) weighs every claim a
  rollout makes, sets aside the ones that conflict with the rest (repeated rollouts of a path
  vote), and spreads each failure's cause over where its path was below the lowest safe height,
  weighted by the delay density. Each generation is planned batch by batch
  (:mod:`.failure_plan`): a ladder of lowered paths first, then copies of a credible success until
  mu of the generation's rollouts are successes (the mean then lands on it), the lowest safe paths
  of the model, and the best of a pool of CMA candidates by the model's predicted f.
* ``local`` and ``window`` (issue 9, kept so that sessions stored with them resume exactly): the
  rules below.

Issue 9's rules (all angles in radians, on the learner's own grid of ``grid`` evenly spaced theta):

* **Failure records.** A failure at theta_fail < pi says: somewhere in the window
  [theta_fail - g, theta_fail] this path was too low (g allows for delayed feedback). A candidate
  whose path lies at or below that failed path plus the margin m where the record binds is
  predicted to fail there; its predicted theta_fail is the earliest such window end.
* **Attribution** (where a record binds, :meth:`FailureModel.effective`). ``local`` (default):
  only on the part of the window where the failed path was below the safe envelope E; where a
  path at least as low is known safe, the cause cannot lie. ``window``: over the whole window
  (issue 9 as written).
* **Safe envelope.** E(theta), the lowest height seen without failure at each theta: successes
  over the whole path, failures at the end of the path (theta_fail = pi) over the part before
  pi - g (a late entry whose delay was cut at pi also reports pi), and an early failure over the
  part before theta_fail - g. Where no path is known safe yet (a last stretch of theta), E is held
  at its last known height. A candidate that goes more than the trust distance d below E is
  predicted to fail where it first does.
* **Label noise.** A contradicted failure record is dropped: with ``local`` attribution one whose
  failed path lies nowhere in its window below E; with ``window`` one with a path known safe
  over the whole window at or below it there. By the monotone prior that path should have failed
  too.
* **Predicted f** replays eq. (6) with the predicted theta_fail and the candidate's own phi_mean;
  a candidate not predicted to fail gets theta_fail = pi, unless it lies within
  ``success_radius`` (control space, Euclidean) of a known success, when it gets that success's
  f (-r_success, eq. 5).

Use (:class:`FailureStructure`, surrogate name ``failure-structure``): each generation

1. cap sigma at ``sigma_cap`` * sigma0;
2. inject the **lowest safe path** into pycma (``es.inject(..., force=True)``): the control points
   in [0, pi/2] that minimise phi_mean subject to phi(theta) >= (failed path + m) wherever a
   failure record binds and phi(theta) >= E(theta) - d wherever E is known; a linear programme,
   since the path is linear in the control points. A second injection (``inject=2``): with
   ``local`` attribution a probe, the same programme without the record that lifts the bound
   most (:meth:`FailureModel.most_binding`; it tests whether that record is real); with
   ``window`` the same programme with twice the margin and half the trust distance;
3. ask a pool of ``pool`` candidates (the injected ones come first), roll out the injected ones
   and the lambda - injections best of the others by the model, tell those lambda.

Where the outcome comes from: a session that has the outcomes calls
:meth:`FailureStructure.observe_outcomes` with each batch's outcomes before it sends the batch's
f-values. Without that call the model recovers them from f itself: f = -10 or -20 is a success,
otherwise theta_fail = (c_contact * phi_mean - f) / (1 - c_contact) (eq. 6) with the learner's own
phi_mean, exact up to the difference between the learner's and the world's sampling of phi_mean
(for the toy world, none).

Files: issue 9's model in :mod:`.failure_model`, the delay-attribution model in
:mod:`.failure_evidence` (its delay posterior in :mod:`.failure_delay`), the batch plan in
:mod:`.failure_plan`, the linear programme in :mod:`.failure_lp`, the strategy here; the batched
mirror in :mod:`knitcap.learn.batched.failure`. Settings: :class:`knitcap.learn.config.FailureSettings`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.learn.config import FailureSettings
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.surrogates.base import Batches, GenerationResult, Surrogate
from knitcap.learn.surrogates.failure_evidence import EvidenceModel
from knitcap.learn.surrogates.failure_lp import lowest_safe_path
from knitcap.learn.surrogates.failure_model import FailureModel, outcome_from_f
from knitcap.learn.surrogates.failure_plan import GenerationState, batch_sizes, plan_batch
from knitcap.outcome import C_CONTACT, Outcome

FloatArray = NDArray[np.float64]


class FailureStructure(Surrogate):
    """The failure-structure learner as a surrogate strategy (module docstring)."""

    name = FailureSettings.name
    wants_outcomes = True

    def __init__(self, settings: FailureSettings | None = None, c_contact: float = C_CONTACT) -> None:
        super().__init__(settings if settings is not None else FailureSettings())
        self.params: FailureSettings = self.settings  # type: ignore[assignment]
        self.c_contact = float(c_contact)
        self.model: FailureModel | EvidenceModel | None = None
        self._pending: list[Outcome] = []
        self.injected_total = 0

    @property
    def delay_rules(self) -> bool:
        """Whether the delay-attribution rules (issue 16) are in use, not issue 9's."""
        return self.params.attribution == "delay"

    def _model(self, n: int) -> Any:
        if self.model is None:
            cls = EvidenceModel if self.delay_rules else FailureModel
            self.model = cls(n, self.params, self.c_contact)
        return self.model

    def observe_outcomes(self, xs: list[FloatArray], outcomes: list[Outcome]) -> None:
        """The outcomes of the batch whose f-values come next (called by the session)."""
        if len(xs) != len(outcomes):
            raise KnitcapError(f"{len(xs)} candidates but {len(outcomes)} outcomes")
        self._pending = list(outcomes)

    def observe(self, x: FloatArray, f: float) -> None:
        model = self._model(int(np.asarray(x).size))
        if self._pending:
            o = self._pending.pop(0)
            model.add(x, o.label, o.theta_fail, f)
            return
        label, tf = outcome_from_f(float(model.path(x)[0].mean()), float(f), self.c_contact)
        model.add(x, label, tf, f)

    def injections(self, n: int) -> list[FloatArray]:
        """The lowest safe path(s) to inject this generation (phenotypes in the box)."""
        model = self._model(n)
        p = self.params
        if p.inject == 0 or model.size == 0:
            return []
        out: list[FloatArray] = []
        first = lowest_safe_path(model)
        if first is not None:
            out.append(first)
        if p.inject == 2:
            if p.attribution == "local":  # a probe: the lowest safe path without the most binding record
                second = lowest_safe_path(model, skip=model.most_binding())
            else:  # a cautious one: twice the margin, half the trust distance
                second = lowest_safe_path(model, 2 * p.margin, p.trust / 2)
            if second is not None and not any(np.array_equal(second, o) for o in out):
                out.append(second)
        return out

    def generation(self, opt: ActiveCMA, max_real: int) -> Batches:
        if self.delay_rules:
            result = yield from self._planned_generation(opt, max_real)
            return result
        lam = opt.popsize
        p = self.params
        if p.pool < lam:
            raise KnitcapError(f"the pool ({p.pool}) must be at least lambda ({lam})")
        opt.cap_sigma(p.sigma_cap)
        model = self._model(opt.dim)
        inj = self.injections(opt.dim)[: lam - 2]
        opt.inject(inj)
        xs = opt.ask(p.pool)
        n_inj = len(inj)
        rest = xs[n_inj:]
        if model.size:
            order = np.argsort(model.predict(np.stack(rest)), kind="stable")[: lam - n_inj]
            chosen = xs[:n_inj] + [rest[i] for i in order]
        else:
            chosen = xs[:n_inj] + rest[: lam - n_inj]
        use = chosen[:max_real]
        values = yield use
        self._observe_all(use, values)
        self._pending = []
        if len(use) < lam:
            return GenerationResult(False, n_real=len(use))
        opt.tell(chosen, values)
        self.injected_total += n_inj
        opt.cap_sigma(p.sigma_cap)
        return GenerationResult(True, list(values), n_real=lam, info={"injected": n_inj})

    def _planned_generation(self, opt: ActiveCMA, max_real: int) -> Batches:
        """One generation batch by batch (:mod:`.failure_plan`): the pool is drawn first, then each
        batch's injections (pycma's ``ask`` of them plus one sample, which is not used, so that
        the random stream does not depend on how many were injected), then its pool picks."""
        lam, p = opt.popsize, self.params
        if p.pool < lam:
            raise KnitcapError(f"the pool ({p.pool}) must be at least lambda ({lam})")
        opt.cap_sigma(p.sigma_cap)
        model = self._model(opt.dim)
        mean = opt.mean_in_box()
        pool = opt.ask(p.pool)
        pool_arr = np.stack(pool)
        taken = np.zeros(len(pool), dtype=bool)
        sizes = [lam] if model.size == 0 else batch_sizes(lam, p.batches)
        gen = GenerationState(start=model.size, left=lam, mu=max(1, lam // 2))  # pycma's mu
        chosen: list[FloatArray] = []
        values: list[float] = []
        n_inj = 0
        for size in sizes:
            inj, picks = plan_batch(model, p, gen, size, pool_arr, taken, mean)
            opt.inject(inj)
            extra = opt.ask(len(inj) + 1)
            batch = [*extra[: len(inj)], *(pool[i] for i in picks)]
            use = batch[: max(0, max_real - len(chosen))]
            if not use:
                return GenerationResult(False, n_real=len(chosen))
            got = yield use
            self._observe_all(use, got)
            self._pending = []
            chosen += use
            values += list(got)
            n_inj += min(len(inj), len(use))
            gen.left -= size
            if len(use) < len(batch):
                return GenerationResult(False, n_real=len(chosen))
        opt.tell(chosen, values)
        self.injected_total += n_inj
        opt.cap_sigma(p.sigma_cap)
        return GenerationResult(True, values, n_real=lam, info={"injected": n_inj})

    # -- explicit state -----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "n": None if self.model is None else self.model.n,
            "records": None if self.model is None else self.model.records(),
            "injected_total": self.injected_total,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.model = None
        if state.get("n") is not None:
            self._model(int(state["n"])).replay(state["records"])
        self.injected_total = int(state.get("injected_total", 0))
        self._pending = []
