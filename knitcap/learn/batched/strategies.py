"""The batched mirror of each surrogate strategy: one generation step for S sessions at once.

A step takes a :class:`GenerationContext` (the batched optimizer, the archive of real rollouts, a
source of standard normals per session, the world, the budget left and the strategy's settings)
and returns :class:`Told` (the generation was told; how many real rollouts it used) or None (the
budget ran out first). Each mirrors one strategy of :mod:`knitcap.learn.surrogates` operation by
operation; ``tests/test_batched_strategies.py`` checks each against the strategy itself on the
same samples. lq-CMA-ES has no mirror (pycma's model is not batched): it runs only on pycma.

:func:`make_step` builds the step of a :class:`~knitcap.learn.config.SurrogateSpec`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.learn.batched.archive import Archive, knn_predict
from knitcap.learn.batched.cma import BatchedCMA
from knitcap.learn.batched.failure import FailureMirror
from knitcap.learn.config import SurrogateSpec
from knitcap.outcome import C_CONTACT

FloatArray = NDArray[np.float64]


@dataclass
class Evaluation:
    """Real rollouts of a batch: f (S x m) and the outcome arrays (see :class:`Archive`)."""

    f: FloatArray
    label: NDArray[np.int8]
    theta_fail: FloatArray


@dataclass
class GenerationContext:
    """What a surrogate step may use: the optimizer, the archive of real rollouts, a source of
    standard normals per session (``draw(n)`` -> S x n x N), the world (``evaluate(points)`` ->
    :class:`Evaluation`, which also archives them), the budget of real rollouts left per session,
    and the strategy's settings (:mod:`knitcap.learn.config`)."""

    opt: BatchedCMA
    archive: Archive
    draw: Callable[[int], FloatArray]
    evaluate: Callable[[FloatArray], Evaluation]
    max_real: int
    settings: Any = None


@dataclass
class Told:
    """The outcome of a generation step: how many real rollouts it used per session."""

    n_real: int


def _roll_out_and_tell(ctx: GenerationContext, geno: FloatArray, pheno: FloatArray) -> Told | None:
    """Roll out the lambda candidates and tell them all; None (rolling out what the budget
    allows) when fewer than lambda real rollouts are left."""
    lam = ctx.opt.k.lam
    if ctx.max_real < lam:
        ctx.evaluate(pheno[:, : ctx.max_real])
        return None
    ev = ctx.evaluate(pheno)
    ctx.opt.tell(geno, ev.f)
    return Told(lam)


def step_none(ctx: GenerationContext) -> Told | None:
    """Plain Active-CMA-ES: ask lambda, roll all out, tell (the mirror of
    :class:`~knitcap.learn.surrogates.base.Surrogate`). None when the budget runs out first (the
    generation is not told)."""
    lam = ctx.opt.k.lam
    geno, pheno = ctx.opt.ask(ctx.draw(lam))
    return _roll_out_and_tell(ctx, geno, pheno)


def step_preselect(ctx: GenerationContext) -> Told | None:
    """kNN preselection (§V (i), :class:`~knitcap.learn.surrogates.knn.KNNPreselect`): ask
    lambda_pre, roll out the lambda best by the model (the first lambda while fewer than k
    rollouts are known), tell those."""
    lam = ctx.opt.k.lam
    st = ctx.settings
    st.check_population(lam)
    geno, pheno = ctx.opt.ask(ctx.draw(st.lambda_pre))
    if ctx.archive.size >= st.k:
        predicted = knn_predict(ctx.archive, pheno, st.k)
        order = np.argsort(predicted, axis=1, kind="stable")[:, :lam]
        geno = np.take_along_axis(geno, order[:, :, None], axis=1)
        pheno = np.take_along_axis(pheno, order[:, :, None], axis=1)
    else:
        geno, pheno = geno[:, :lam], pheno[:, :lam]
    return _roll_out_and_tell(ctx, geno, pheno)


def step_replace(ctx: GenerationContext) -> Told | None:
    """kNN replacement (§V (ii), :class:`~knitcap.learn.surrogates.knn.KNNReplace`): ask lambda,
    roll out the first lambda - round(fraction * lambda), predict the rest with the model (trained
    on this generation's real rollouts too), tell all lambda."""
    lam = ctx.opt.k.lam
    st = ctx.settings
    geno, pheno = ctx.opt.ask(ctx.draw(lam))
    n_model = round(st.fraction * lam) if ctx.archive.size >= st.k else 0
    n_model = min(n_model, lam - 1)
    n_real = lam - n_model
    if ctx.max_real < n_real:
        ctx.evaluate(pheno[:, : ctx.max_real])
        return None
    ev = ctx.evaluate(pheno[:, :n_real])
    f = ev.f
    if n_model:
        f = np.concatenate([f, knn_predict(ctx.archive, pheno[:, n_real:], st.k)], axis=1)
    ctx.opt.tell(geno, f)
    return Told(n_real)


class FailureStep(FailureMirror):
    """The failure-structure learner (:class:`~knitcap.learn.surrogates.failure.FailureStructure`)
    as a batched step; its logic, and how it mirrors the strategy, in :mod:`.failure`."""

    def __call__(self, ctx: GenerationContext) -> Told | None:
        return Told(ctx.opt.k.lam) if self.step(ctx) else None


Step = Callable[[GenerationContext], "Told | None"]
BATCHED_SURROGATES = ("none", "preselect", "replace", "failure-structure")


def make_step(spec: SurrogateSpec, c_contact: float = C_CONTACT) -> Step:
    """The batched step of the strategy ``spec`` (a fresh one: a step may keep per-session state)."""
    if spec.name == "none":
        return step_none
    if spec.name == "preselect":
        return step_preselect
    if spec.name == "replace":
        return step_replace
    if spec.name == "failure-structure":
        return FailureStep(spec.settings, c_contact)  # type: ignore[arg-type]
    raise KnitcapError(
        f"the batched engine has no surrogate {spec.name!r}; choose one of {', '.join(BATCHED_SURROGATES)} "
        "(lq runs on the pycma engine)"
    )
