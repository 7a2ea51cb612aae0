"""Label noise: a world whose reported outcomes are wrong now and then (beyond the paper).

### Description

:class:`NoisyWorld` wraps any world (:class:`~knitcap.worlds.base.World`) and corrupts the label
of a rollout with probability ``noise``, as an operator or a sensor that misjudges a rollout
would. Two kinds of corruption (``mode``):

* ``"flip"``: the label is reversed. A success (or a perfect run) is reported as a failure at an
  angle uniform in [0, pi]; a failure is reported as ``"successful"``. This is the toy family's
  noise (:mod:`knitcap.worlds.toy_family`).
* ``"false-failure"``: whatever happened, a failure is reported at an angle uniform in [0, pi]
  (a failure moves to another angle; the label noise of the learner study in
  docs/results/learners.md).

phi_mean is kept (it is measured, not judged).

### Outcome

The wrapped world's outcome, or its corrupted version with ``details["noise"] = True`` and the
true label and theta_fail in ``details["true_label"]`` and ``details["true_theta_fail"]`` (a
learner must not read them; they are there for the analysis). ``in_success_region`` (the stop
rule's oracle) is the wrapped world's: the truth, not the labels.

### Randomness

Whether and how a rollout is corrupted is drawn from the stream
``[rollout seed, knitcap.seeds.LABEL_NOISE]`` (one uniform number, then the angle), independent
of the wrapped world's own use of the seed; the same policy and seed give the same outcome, and
:meth:`NoisyWorld.rollout_batch` gives what a loop over :meth:`NoisyWorld.rollout` gives. A
rollout without a seed (``seed=None``) draws from fresh entropy.

### Parameters

``world`` (the wrapped world), ``noise`` (a probability in [0, 1]) and ``mode`` (``"flip"`` or
``"false-failure"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from knitcap import seeds
from knitcap.checks import check_choice, check_float
from knitcap.outcome import Outcome
from knitcap.policy.spline import Policy

NOISE_MODES = ("flip", "false-failure")


def noise_generator(seed: int | None) -> np.random.Generator:
    """The label-noise stream of the rollout with world seed ``seed`` (module docstring)."""
    if seed is None:
        return np.random.default_rng()
    return seeds.generator(int(seed), seeds.LABEL_NOISE)


def corrupt(outcome: Outcome, seed: int | None, noise: float, mode: str = "flip") -> Outcome:
    """``outcome`` as a noisy observer reports it (module docstring): unchanged with probability
    1 - ``noise``, else corrupted as ``mode`` says."""
    if noise <= 0.0:
        return outcome
    rng = noise_generator(seed)
    if rng.random() >= noise:
        return outcome
    t = float(rng.uniform(0.0, math.pi))
    details = {
        **outcome.details,
        "noise": True,
        "true_label": outcome.label,
        "true_theta_fail": outcome.theta_fail,
    }
    if mode == "flip" and outcome.label == "failed":
        return Outcome("successful", outcome.phi_mean, details=details)
    return Outcome("failed", outcome.phi_mean, theta_fail=t, details=details)


class NoisyWorld:
    """A world whose labels lie with probability ``noise`` (module docstring)."""

    def __init__(self, world: Any, noise: float, mode: str = "flip") -> None:
        self.world = world
        self.noise = check_float("the label noise", noise, 0.0, 1.0)
        self.mode = check_choice("the label-noise mode", mode, NOISE_MODES)
        self.name = f"{getattr(world, 'name', type(world).__name__)}+noise"

    @property
    def geometry(self) -> Any:
        """The wrapped world's geometry (for a toy world)."""
        return self.world.geometry

    def in_success_region(self, controls: Any) -> bool:
        """The wrapped world's success region (the truth, not the labels)."""
        return bool(self.world.in_success_region(controls))

    def describe(self) -> dict[str, Any]:
        """The wrapped world's description with the noise."""
        inner = self.world.describe() if hasattr(self.world, "describe") else {}
        return {**inner, "label_noise": {"probability": self.noise, "mode": self.mode}}

    def rollout(self, policy: Policy, *, seed: int | None = None) -> Outcome:
        """The wrapped world's outcome as a noisy observer reports it."""
        return corrupt(self.world.rollout(policy, seed=seed), seed, self.noise, self.mode)

    def rollout_batch(self, policies: Sequence[Policy], seeds: Sequence[int | None]) -> list[Outcome]:
        """:meth:`rollout` for a batch (the wrapped world's batch, then the noise per rollout)."""
        if hasattr(self.world, "rollout_batch"):
            outs = self.world.rollout_batch(list(policies), list(seeds))
        else:
            outs = [self.world.rollout(p, seed=s) for p, s in zip(policies, seeds, strict=True)]
        return [corrupt(o, s, self.noise, self.mode) for o, s in zip(outs, seeds, strict=True)]
