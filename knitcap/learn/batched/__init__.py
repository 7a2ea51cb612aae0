"""The batched engine: many independent learning sessions advanced in lockstep in NumPy (§VII-B).

* :mod:`.cma`: Active-CMA-ES for S sessions at once, operation by operation pycma's (constants,
  sampling, tell, the box transform);
* :mod:`.archive`: the real rollouts of every session and the kNN model on them;
* :mod:`.strategies`: the batched mirror of each surrogate strategy (one generation step), the
  failure-structure learner's in :mod:`.failure`;
* :mod:`.engine`: :func:`run_sessions`, the loop of one setting.
"""

from __future__ import annotations

from knitcap.learn.batched.archive import Archive, knn_predict
from knitcap.learn.batched.cma import BatchedCMA, CMAConstants, bound_inverse, bound_transform, cma_constants
from knitcap.learn.batched.engine import run_sessions
from knitcap.learn.batched.strategies import (
    BATCHED_SURROGATES,
    Evaluation,
    FailureStep,
    GenerationContext,
    Told,
    make_step,
    step_none,
    step_preselect,
    step_replace,
)

__all__ = [
    "BATCHED_SURROGATES",
    "Archive",
    "BatchedCMA",
    "CMAConstants",
    "Evaluation",
    "FailureStep",
    "GenerationContext",
    "Told",
    "bound_inverse",
    "bound_transform",
    "cma_constants",
    "knn_predict",
    "make_step",
    "run_sessions",
    "step_none",
    "step_preselect",
    "step_replace",
]
