"""Each batched strategy mirrors its pycma strategy: for the same standard normals and the same
world, a batched session of one rolls out the same candidates and ends at the same mean."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from knitcap.learn.batched import Archive, BatchedCMA, Evaluation, GenerationContext, cma_constants, make_step
from knitcap.learn.config import SessionConfig, SurrogateSpec
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.surrogates import make_surrogate
from knitcap.outcome import objective, objective_arrays
from knitcap.policy.spline import Policy
from knitcap.worlds.toy import ToyGeometry, ToyWorld
from knitcap.worlds.toy_batched import BatchedToy

WORLD = ToyWorld(replace(ToyGeometry.load(), sigma_delay=0.0))  # no randomness but the samples
ARRAYS = BatchedToy(WORLD)
GENERATIONS = 6
DELAYED = ToyWorld(replace(ToyGeometry.load(), sigma_delay=math.pi / 4))
"""A delay (the same draw for every rollout: seed 0), so that failures at the release leave the end of
the envelope unknown and the release tail changes what is rolled out."""
Z0 = float(np.random.default_rng(0).standard_normal())
"""The standard normal behind the delay of a rollout with seed 0 (the batched toy takes it as z)."""


class Normals:
    """One stream of standard normals, handed out as pycma's randn(m, N) or the engine's draw(m)."""

    def __init__(self, seed: int, n: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.n = n

    def randn(self, m: int, n: int) -> np.ndarray:
        assert n == self.n
        return self.rng.standard_normal((m, n))


def pycma_session(
    spec: SurrogateSpec, seed: int, world: ToyWorld = WORLD
) -> tuple[list[np.ndarray], np.ndarray]:
    cfg = SessionConfig(seed=seed, surrogate=spec)
    normals = Normals(seed, cfg.n_controls)
    opt = ActiveCMA(cfg.initial_mean(), cfg.sigma0, seed=1, options={"randn": normals.randn})
    sur = make_surrogate(spec, c_contact=cfg.c_contact)
    rolled = []
    for _ in range(GENERATIONS):
        coro = sur.generation(opt, 10_000)
        xs = next(coro)
        while True:
            rolled.append(np.stack(xs))
            outs = world.rollout_batch([Policy(x) for x in xs], [0] * len(xs))
            sur.observe_outcomes(xs, outs)
            try:
                xs = coro.send([objective(o, cfg.c_contact) for o in outs])
            except StopIteration as stop:
                assert stop.value.told
                break
    return rolled, opt.mean_in_box()


def batched_session(
    spec: SurrogateSpec, seed: int, world: ToyWorld = WORLD
) -> tuple[list[np.ndarray], np.ndarray]:
    cfg = SessionConfig(seed=seed, surrogate=spec)
    arrays = ARRAYS if world is WORLD else BatchedToy(world)
    n = cfg.n_controls
    normals = Normals(seed, n)
    opt = BatchedCMA(cma_constants(n, None, cfg.sigma0), cfg.initial_mean()[None, :])
    archive = Archive.empty(1, 2000, n)
    rolled: list[np.ndarray] = []

    def evaluate(points: np.ndarray) -> Evaluation:
        label, tf, pm = arrays.outcomes(points, np.full(points.shape[:2], Z0))
        f = objective_arrays(label, tf, pm, cfg.c_contact)
        archive.add(points, f, label, tf)
        rolled.append(points[0].copy())
        return Evaluation(f, label, tf)

    step = make_step(spec, cfg.c_contact)
    for _ in range(GENERATIONS):
        ctx = GenerationContext(
            opt, archive, lambda m: normals.randn(m, n)[None], evaluate, 10_000, spec.settings
        )
        assert step(ctx) is not None
    return rolled, opt.mean_in_box()[0]


SPECS = {
    "none": SurrogateSpec.of("none"),
    "preselect": SurrogateSpec.of("preselect"),
    "replace": SurrogateSpec.of("replace"),
    "failure-structure without injection": SurrogateSpec.of(
        "failure-structure", failure_inject=0, failure_exploit=0, failure_ladder=0
    ),
    "failure-structure without injection, 3 batches": SurrogateSpec.of(
        "failure-structure", failure_inject=0, failure_exploit=0, failure_ladder=0, failure_batches=3
    ),
    "failure-structure without injection, 3 batches, the release tail": SurrogateSpec.of(
        "failure-structure",
        failure_inject=0,
        failure_exploit=0,
        failure_ladder=0,
        failure_batches=3,
        failure_tail="release",
    ),
    "failure-structure without injection, issue 9's rules": SurrogateSpec.of(
        "failure-structure", failure_inject=0, failure_attribution="local"
    ),
}


@pytest.mark.parametrize("name", list(SPECS))
@pytest.mark.parametrize("seed", [3, 8])
def test_batched_step_mirrors_the_strategy(name: str, seed: int) -> None:
    spec = SPECS[name]
    world = DELAYED if "tail" in name else WORLD
    ref_rolled, ref_mean = pycma_session(spec, seed, world)
    got_rolled, got_mean = batched_session(spec, seed, world)
    assert len(got_rolled) == len(ref_rolled)
    for a, b in zip(got_rolled, ref_rolled, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got_mean, ref_mean, rtol=0, atol=1e-9)


def test_the_batched_failure_step_injects_the_lowest_safe_path() -> None:
    """With injection (pycma's special handling of injected solutions is not mirrored), the first
    candidate of every later generation is the strategy's lowest safe path."""
    spec = SurrogateSpec.of("failure-structure", failure_inject=1, failure_attribution="local")
    rolled, _ = batched_session(spec, 5)
    ref = make_surrogate(spec)
    lam = SessionConfig().lam
    for gen, points in enumerate(rolled):
        if gen:
            inj = ref.injections(6)
            assert inj and np.allclose(points[0], inj[0], atol=1e-9)
        outs = WORLD.rollout_batch([Policy(x) for x in points], [0] * len(points))
        ref.observe_outcomes(list(points), outs)
        for x, o in zip(points, outs, strict=True):
            ref.observe(x, objective(o))
        assert points.shape == (lam, 6) and math.isfinite(points.sum())
