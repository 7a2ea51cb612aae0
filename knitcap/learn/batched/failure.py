"""The failure-structure learner as a batched step (its mirror of :mod:`knitcap.learn.surrogates.failure`).

:class:`FailureMirror` is the step's logic (:class:`~.strategies.FailureStep`, in
:mod:`.strategies`, gives it the step signature: a :class:`~.strategies.GenerationContext` in, a
:class:`~.strategies.Told` or None out). It keeps one
model per session, fed from the archive (label, theta_fail, f and the points); when
``run_sessions`` drops finished sessions the models are matched to the remaining archive rows by
their first rollout. One step object serves one ``run_sessions`` call.

* **Delay attribution** (``failure_attribution = "delay"``, the default): the strategy's own plan.
  Per generation sigma is capped, the pool of ``pool`` candidates is drawn, and each batch is
  planned for every session by :func:`~knitcap.learn.surrogates.failure_plan.plan_batch` (the
  function the pycma strategy calls), the injections turned into genotypes by the inverse box
  transform; one standard normal per session and batch is drawn and not used, as the pycma
  strategy's ``ask`` of its injections plus one sample draws it. So for the same normals both
  engines roll out the same first generation, and for the same records and pool the same batch.
  pycma gives injected solutions no negative weight in ``tell``; the batched engine tells every
  candidate alike, so later generations agree in distribution only.
* **Issue 9's rules** (``local`` and ``window``): each session's lowest safe path replaces its
  first candidate (as a genotype), and the lambda - 1 others are the best of ``pool`` candidates
  by the session's model.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.learn.batched.cma import bound_inverse
from knitcap.learn.config import FailureSettings
from knitcap.learn.surrogates.failure_evidence import EvidenceModel
from knitcap.learn.surrogates.failure_lp import lowest_safe_path
from knitcap.learn.surrogates.failure_model import FAILED, FailureModel
from knitcap.learn.surrogates.failure_plan import GenerationState, batch_sizes, plan_batch
from knitcap.outcome import C_CONTACT

FloatArray = NDArray[np.float64]


class FailureMirror:
    """The failure-structure learner's batched generation (module docstring)."""

    def __init__(self, settings: FailureSettings | None = None, c_contact: float = C_CONTACT) -> None:
        self.params = settings if settings is not None else FailureSettings()
        self.c_contact = float(c_contact)
        self.models: list[Any] = []
        self.seen = 0

    def _new_model(self, n: int) -> Any:
        cls = EvidenceModel if self.params.attribution == "delay" else FailureModel
        return cls(n, self.params, self.c_contact)

    def _sync(self, arch: Any, n: int, s: int) -> None:
        if not self.models:
            self.models = [self._new_model(n) for _ in range(s)]
        elif len(self.models) != s:
            by_first = {m.x[0].tobytes(): m for m in self.models if m.size}
            try:
                self.models = [by_first[np.asarray(arch.x[j, 0], dtype=float).tobytes()] for j in range(s)]
            except KeyError:
                raise KnitcapError("the session models are out of step with the archive") from None
        for j, model in enumerate(self.models):
            for a in range(model.size, arch.size):
                code = int(arch.label[j, a])
                tf = float(arch.theta_fail[j, a]) if code == FAILED else None
                model.add(arch.x[j, a], code, tf, float(arch.f[j, a]))
        self.seen = arch.size

    def step(self, ctx: Any) -> bool:
        """One generation of every session of ``ctx``; False when the budget ran out first (the
        generation is not told)."""
        opt, p = ctx.opt, self.params
        lam, n, s = opt.k.lam, opt.k.n, opt.size
        if p.pool < lam:
            raise KnitcapError(f"the pool ({p.pool}) must be at least lambda ({lam})")
        self._sync(ctx.archive, n, s)
        cap = p.sigma_cap * opt.k.sigma0
        opt.sigma = np.minimum(opt.sigma, cap)
        if p.attribution == "delay":
            told = self._planned(ctx)
        else:
            told = self._issue9(ctx)
        if told:
            opt.sigma = np.minimum(opt.sigma, cap)
        return told

    def _planned(self, ctx: Any) -> bool:
        opt, p = ctx.opt, self.params
        lam, n, s = opt.k.lam, opt.k.n, opt.size
        mean = opt.mean_in_box()
        geno, pheno = opt.ask(ctx.draw(p.pool))
        taken = np.zeros((s, p.pool), dtype=bool)
        first = [m.size == 0 for m in self.models]
        if any(first) and not all(first):  # pragma: no cover - sessions start together
            raise KnitcapError("the sessions of a batched run must start together")
        sizes = [lam] if first[0] else batch_sizes(lam, p.batches)
        gens = [GenerationState(start=m.size, left=lam, mu=max(1, lam // 2)) for m in self.models]
        chosen_g = np.empty((s, lam, n))
        chosen_p = np.empty((s, lam, n))
        at = 0
        for size in sizes:
            ctx.draw(1)  # the sample the pycma strategy asks with its injections and does not use
            for j, model in enumerate(self.models):
                inj, picks = plan_batch(model, p, gens[j], size, pheno[j], taken[j], mean[j])
                for r, x in enumerate(inj):
                    chosen_p[j, at + r] = x
                    chosen_g[j, at + r] = bound_inverse(x, opt.k)
                r0 = at + len(inj)
                chosen_p[j, r0 : at + size] = pheno[j, picks]
                chosen_g[j, r0 : at + size] = geno[j, picks]
                gens[j].left -= size
            room = ctx.max_real - at
            if room < size:
                if room > 0:
                    ctx.evaluate(chosen_p[:, at : at + room])
                return False
            ctx.evaluate(chosen_p[:, at : at + size])
            at += size
            if at < lam:
                self._sync(ctx.archive, n, s)
        ev_f = ctx.archive.f[:, ctx.archive.size - lam : ctx.archive.size]
        opt.tell(chosen_g, ev_f)
        return True

    def _issue9(self, ctx: Any) -> bool:
        opt, p = ctx.opt, self.params
        lam, n, s = opt.k.lam, opt.k.n, opt.size
        geno, pheno = opt.ask(ctx.draw(p.pool))
        chosen_g = np.empty((s, lam, n))
        chosen_p = np.empty((s, lam, n))
        for j, model in enumerate(self.models):
            inj = lowest_safe_path(model) if p.inject and model.size else None
            r = 0 if inj is None else 1
            if model.size:
                order = np.argsort(model.predict(pheno[j, r:]), kind="stable")[: lam - r] + r
            else:
                order = np.arange(r, lam)
            chosen_g[j, r:], chosen_p[j, r:] = geno[j, order], pheno[j, order]
            if inj is not None:
                chosen_p[j, 0] = inj
                chosen_g[j, 0] = bound_inverse(inj, opt.k)
        if ctx.max_real < lam:
            ctx.evaluate(chosen_p[:, : ctx.max_real])
            return False
        ev = ctx.evaluate(chosen_p)
        opt.tell(chosen_g, ev.f)
        return True
