"""One learning session of the learner studies, and the learners they compare (§V, §VII-B).

A session is the toy session of §VII-B run by :class:`~knitcap.learn.session.LearningSession`
(no store): Active-CMA-ES (sigma0 = pi/8, lambda = 9 for N = 6) from a random high, safe mean
(control points uniform in [1.0, 1.5]), a surrogate strategy, the toy's stop rule (the CMA mean,
mapped into the box, lies in the world's success region, checked after each generation) and a
budget of 300 real rollouts (the last generation is cut at the budget). The session hands each
batch's outcomes to the surrogate itself. Session seeds come from the named streams of
:mod:`knitcap.seeds`, so the learners of a comparison start from the same means and roll out
with the same seeds (paired comparisons).

Learners (:data:`LEARNERS`, :func:`learner_spec`): ``paper`` (kNN preselection, lambda_pre = 60,
k = 2: the paper's method, the session's default), ``failure`` (the failure-structure learner with
the defaults of :class:`~knitcap.learn.config.FailureSettings`: delay attribution, issue 16),
``failure-local`` (issue 9's learner: local attribution, the default before issue 16),
``failure-window`` (issue 9's rules as written: whole-window attribution), ``none`` (plain
Active-CMA-ES) and ``lq`` (pycma's lq-CMA-ES surrogate).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.learn.config import SessionConfig, SurrogateSpec
from knitcap.learn.session import LearningSession

PI = math.pi
BUDGET = 300
CHECKPOINTS = (150, 300)
LEARNERS: dict[str, str] = {
    "paper": "paper: Active-CMA-ES + kNN preselection (60, k = 2)",
    "failure": "failure-structure learner (delay attribution, issue 16)",
    "failure-local": "failure-structure, local attribution (issue 9)",
    "failure-window": "failure-structure, whole-window attribution (issue 9 as written)",
    "none": "plain Active-CMA-ES",
    "lq": "lq-CMA-ES (pycma)",
}


def learner_spec(name: str, failure_params: Mapping[str, Any] | None = None) -> SurrogateSpec:
    """The surrogate of learner ``name`` (:data:`LEARNERS`); ``failure_params`` (flat names of
    :class:`~knitcap.learn.config.FailureSettings`, ``failure_window=...``) apply to the
    failure-structure learners only."""
    fp = dict(failure_params or {})
    if name == "paper":
        return SurrogateSpec.of("preselect", k=2, lambda_pre=60)
    if name == "failure":
        return SurrogateSpec.of("failure-structure", **fp)
    if name == "failure-local":
        return SurrogateSpec.of("failure-structure", **{**fp, "failure_attribution": "local"})
    if name == "failure-window":
        return SurrogateSpec.of("failure-structure", **{**fp, "failure_attribution": "window"})
    if name == "none":
        return SurrogateSpec.of("none")
    if name == "lq":
        return SurrogateSpec.of("lq")
    raise KnitcapError(f"unknown learner {name!r}; choose one of {', '.join(LEARNERS)}")


def check_learners(names: Sequence[str]) -> tuple[str, ...]:
    """The learner names, checked (a one-line error names the unknown one)."""
    out = tuple(names)
    if not out:
        raise KnitcapError("name at least one learner")
    for n in out:
        if n not in LEARNERS:
            raise KnitcapError(f"unknown learner {n!r}; choose one of {', '.join(LEARNERS)}")
    if len(set(out)) != len(out):
        raise KnitcapError(f"a learner is named twice in {', '.join(out)}")
    return out


@dataclass(frozen=True)
class SessionRun:
    """One session: solved within the budget, the real rollouts it used, what it did."""

    seed: int
    solved: bool
    rollouts: int
    generations: int
    mean: list[float]
    cpu_s: float = 0.0

    @property
    def to_solve(self) -> float:
        """Rollouts to solve, NaN when unsolved."""
        return float(self.rollouts) if self.solved else math.nan


def run_session(
    spec: SurrogateSpec,
    world: Any,
    seed: int,
    *,
    max_rollouts: int = BUDGET,
    n_controls: int = 6,
    sigma0: float = PI / 8,
) -> SessionRun:
    """One session (module docstring) with surrogate ``spec`` in ``world`` from ``seed``."""
    cfg = SessionConfig(
        n_controls=n_controls,
        sigma0=sigma0,
        seed=int(seed),
        surrogate=spec,
        max_rollouts=max_rollouts,
        stop_rule="success-region",
    )
    t0 = time.process_time()
    res = LearningSession.create(world, cfg).run()
    return SessionRun(
        int(seed), res.solved, res.rollouts, res.generations, res.mean, time.process_time() - t0
    )


def summarize(values: Sequence[float], max_rollouts: int = BUDGET) -> dict[str, Any]:
    """Solved within 150 and within the budget (Wilson 95 % intervals) and the median rollouts to
    solve (unsolved sessions count as never solved; None when half or more are) of rollouts-to-
    solve values (NaN = unsolved)."""
    from knitcap.studies.stats import median_interval, wilson

    v = np.asarray(values, dtype=float)
    n = int(v.size)
    out: dict[str, Any] = {"sessions": n}
    for c in CHECKPOINTS:
        if c > max_rollouts:
            continue
        k = int(np.sum(v <= c))
        out[f"solved_{c}"] = k / n if n else math.nan
        out[f"ci_{c}"] = list(wilson(k, n))
    if n:
        med, lo, hi = median_interval(v)
        out["median"] = med if math.isfinite(med) else None
        out["median_ci"] = [lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None]
    else:
        out["median"], out["median_ci"] = None, [None, None]
    out["mean_solved"] = float(np.nanmean(v)) if np.any(~np.isnan(v)) else None
    return out


def pct(x: float) -> str:
    """A share as ``12.3 %``."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def median_text(m: float | None, budget: int = BUDGET) -> str:
    """A median of rollouts to solve (None: more than the budget)."""
    return f"> {budget}" if m is None else f"{m:g}"


def json_ready(value: Any) -> Any:
    """``value`` with NaN and infinite floats as None and NumPy numbers as Python ones (JSON)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value
