"""What the failure-structure learner rolls out, batch by batch (delay attribution; beyond the paper).

One generation of lambda rollouts is made in ``batches`` batches of near-equal size; each batch is
planned from everything rolled out before it (on a robot the rollouts are sequential anyway), and
the generation is told to Active-CMA-ES once all lambda are in. The plan of a batch
(:func:`plan_batch`), in order:

1. **The first generation** (nothing known yet): one batch, the *ladder*: the initial mean lowered
   by ``ladder_step``, 2 ``ladder_step``, ... (``ladder`` paths, at most lambda - 2, clipped to
   [0, pi/2]); the failures they report, early or at the release, say where the edge below the
   success region lies along the whole path at once.
2. **Exploit** a credible success: if the model holds one and there are enough rollouts left in
   the generation for mu successes (the mean of Active-CMA-ES is the weighted mean of the mu best,
   so when mu of them are successes it is a convex combination of successes, inside the success
   region when that region is convex, as the toy's is), roll out copies of the latest credible
   success until the generation holds ``exploit`` credible successes. The copies also test the
   success: if it was a lying label, they come back failures and outvote it.
3. **Probe**: the lowest safe path of the model (:mod:`.failure_lp`) and, with ``inject`` = 2, the
   same without the record that binds most (it tests whether that record is real), each only if
   its path differs by more than ``copy_tol`` from every path rolled out or planned already.
4. The rest of the batch: the best untaken candidates of the generation's pool (``pool`` draws
   from the CMA distribution) by the model's predicted f; before the model knows anything, the
   first untaken ones.

The pycma strategy (:class:`~.failure.FailureStructure`) and the batched mirror
(:mod:`knitcap.learn.batched.failure`) both call :func:`plan_batch`, so for the same records and
pool they roll out the same points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from knitcap.learn.config import FailureSettings
from knitcap.learn.surrogates.failure_evidence import EvidenceModel
from knitcap.learn.surrogates.failure_lp import lowest_safe_path
from knitcap.policy.spline import PHI_MAX

FloatArray = NDArray[np.float64]


def batch_sizes(lam: int, batches: int) -> list[int]:
    """lambda split into ``batches`` batches of near-equal size, the larger ones last."""
    k = max(1, min(int(batches), int(lam)))
    base, extra = divmod(int(lam), k)
    return [base + (1 if i >= k - extra else 0) for i in range(k)]


def ladder(mean: FloatArray, rungs: int, step: float) -> list[FloatArray]:
    """The initial mean lowered by step, 2 step, ... (``rungs`` paths, clipped to [0, pi/2])."""
    m = np.asarray(mean, dtype=float)
    return [np.clip(m - k * float(step), 0.0, PHI_MAX) for k in range(1, int(rungs) + 1)]


@dataclass
class GenerationState:
    """Where the generation is: the model size when it began, the rollouts left in it (this batch
    included), the mu of the optimizer."""

    start: int
    left: int
    mu: int


def _novel(model: EvidenceModel, x: FloatArray, planned: list[FloatArray]) -> bool:
    """Whether the path of ``x`` differs (by more than ``copy_tol``, sup norm) from every path
    rolled out or planned already: a probe the model has seen adds nothing."""
    q = model.path(x)[0]
    tol = model.params.copy_tol
    seen = [*model.paths, *(model.path(o)[0] for o in planned)]
    return not seen or bool(np.min(np.max(np.abs(np.asarray(seen) - q), axis=1)) > tol)


def plan_batch(
    model: EvidenceModel,
    settings: FailureSettings,
    gen: GenerationState,
    slots: int,
    pool: FloatArray,
    taken: NDArray[np.bool_],
    mean: FloatArray,
) -> tuple[list[FloatArray], list[int]]:
    """The injections (points in the box, rolled out first) and the pool indices (rolled out after
    them) of the next batch of ``slots`` rollouts (module docstring); marks the pool indices taken."""
    p = settings
    lam_left = gen.left
    inj: list[FloatArray] = []
    if model.size == 0:
        inj = ladder(mean, min(p.ladder, max(0, slots - 2)), p.ladder_step) if p.ladder else []
    else:
        wins = model.successes()
        if wins and p.exploit:
            have = sum(1 for i in wins if i >= gen.start)
            if have < p.exploit and lam_left + have >= gen.mu:
                inj = [model.x[wins[-1]].copy()] * min(slots, p.exploit - have)
        if len(inj) < slots and p.inject:
            probes = [lowest_safe_path(model, objective=p.objective)]
            if p.inject == 2:
                probes.append(lowest_safe_path(model, skip=model.most_binding(), objective=p.objective))
            for x in probes:
                if len(inj) < slots and x is not None and _novel(model, x, inj):
                    inj.append(x)
    inj = inj[:slots]
    k = slots - len(inj)
    free = np.nonzero(~taken)[0]
    if k <= 0 or free.size == 0:
        return inj, []
    if model.size:
        order = np.argsort(model.predict(pool[free]), kind="stable")[:k]
        picks = free[order]
    else:
        picks = free[:k]
    taken[picks] = True
    return inj, [int(i) for i in picks]
