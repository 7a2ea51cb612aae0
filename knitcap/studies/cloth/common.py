"""What the cloth studies share: a world per worker process, the trials of a policy, CSV helpers."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from knitcap import seeds
from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy
from knitcap.studies import stats

#: the seed stream of a cloth study's trials: ``[study seed, STUDY_TRIAL, ...]``
STUDY_TRIAL = 15
_WORLDS: dict[str, Any] = {}


def world_key(params: dict[str, Any]) -> str:
    """The canonical JSON of a cloth world's parameters (the cache key of :func:`cached_world`)."""
    return json.dumps(params, sort_keys=True, default=str)


def cached_world(params: dict[str, Any] | str) -> Any:
    """The cloth world with these parameters in this process, built once (its models are kept
    between tasks: a worker process of a study builds each model once)."""
    key = params if isinstance(params, str) else world_key(params)
    w = _WORLDS.get(key)
    if w is None:
        from knitcap.worlds.base import make_world

        w = make_world("cloth", **{**json.loads(key), "workers": 0})
        for scale in cap_scales(w):  # every model once, so that no rollout's time includes a build
            w.sim_for(scale)
        _WORLDS[key] = w
    return w


def cap_scales(world: Any) -> list[float]:
    """Every cap size the world's variability can draw (rounded as it rounds them)."""
    v = world.variability
    if v.cap_size is None:
        return [1.0]
    lo, hi = (round(x / v.cap_size_step) for x in v.cap_size)
    return sorted({1.0, *(round(k * v.cap_size_step, 10) for k in range(lo, hi + 1))})


def world_params(deterministic: bool = False, **extra: Any) -> dict[str, Any]:
    """The world parameters of a study: the benchmark's variability, or none (``--deterministic``)."""
    out: dict[str, Any] = dict(extra)
    if deterministic:
        out["variability"] = "none"
    return out


def trial_seed(study_seed: int, *index: int) -> int:
    """The rollout seed of a study's trial ``index`` (stream ``[study seed, STUDY_TRIAL, *index]``)."""
    return seeds.derive(study_seed, STUDY_TRIAL, *index)


def evaluation_seeds(session_seed: int, trials: int, evaluation: int = 0) -> list[int]:
    """The seeds of ``trials`` evaluation rollouts of a session's final policy
    (stream ``[session seed, EVALUATION, evaluation, trial]``)."""
    return [seeds.derive(session_seed, seeds.EVALUATION, evaluation, i) for i in range(trials)]


def kind(outcome: Any) -> str:
    """ "perfect", "successful", "slip" (failed on the path) or "release" (failed at pi)."""
    if outcome.label != "failed":
        return outcome.label
    return "slip" if outcome.details.get("slip") else "release"


def evaluate(world: Any, controls: Sequence[float], trial_seeds: Sequence[int]) -> dict[str, Any]:
    """Roll ``controls`` out once per seed; the counts of each kind and the success and perfect
    rates with Wilson intervals."""
    policy = Policy(np.asarray(controls, float))
    kinds = [kind(world.rollout(policy, seed=int(s))) for s in trial_seeds]
    success = [k in ("successful", "perfect") for k in kinds]
    perfect = [k == "perfect" for k in kinds]
    return {
        "trials": len(kinds),
        "kinds": kinds,
        "success": stats.rate(success),
        "perfect": stats.rate(perfect),
    }


def parse_floats(text: str, name: str) -> list[float]:
    """Comma-separated numbers (a one-line error otherwise)."""
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise KnitcapError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not out or not all(math.isfinite(x) for x in out):
        raise KnitcapError(f"{name} must be finite numbers, got {text!r}")
    return out


def fmt_rate(r: dict[str, Any]) -> str:
    """``k/n = p [lo, hi]`` of a :func:`knitcap.studies.stats.rate`."""
    lo, hi = r["ci95"]
    return f"{r['k']}/{r['n']} = {r['rate']:.2f} [{lo:.2f}, {hi:.2f}]"


def jsonable(value: Any) -> Any:
    """``value`` with every non-finite float as None (JSON has no infinity; a median of sessions
    that never reached the stop rule is +inf)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value
