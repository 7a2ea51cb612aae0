"""The surrogate strategies' settings: one frozen settings class a strategy, as pycma's
``fitness_models`` has (§V; the failure-structure learner beyond the paper), each field a
:class:`~knitcap.learn.params.Param` with its default, bounds and help. :mod:`knitcap.learn.config`
nests one of them in a session's :class:`~knitcap.learn.config.SurrogateSpec` and re-exports them.

Adding a strategy: its settings class here, its name in :data:`SURROGATE_SETTINGS`, the strategy in
:mod:`knitcap.learn.surrogates`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from knitcap.errors import KnitcapError
from knitcap.learn.params import Param, Settings, param

PHI_MAX = math.pi / 2
LAMBDA_MAX = 200
CANDIDATES_MAX = 10_000


K = Param("k", int, 2, "neighbours of the kNN surrogate model", 1, 50)
LAMBDA_PRE = Param(
    "lambda_pre", int, 60, "candidates drawn per generation for kNN preselection", 2, CANDIDATES_MAX
)


@dataclass(frozen=True)
class NoneSettings(Settings):
    """Plain Active-CMA-ES: every candidate is rolled out."""

    name: ClassVar[str] = "none"
    description: ClassVar[str] = "plain Active-CMA-ES"


@dataclass(frozen=True)
class PreselectSettings(Settings):
    """kNN preselection (§V (i)): ask lambda_pre, roll out the lambda best by the kNN model."""

    name: ClassVar[str] = "preselect"
    description: ClassVar[str] = "kNN preselection (the paper's method)"
    k: int = param(K)
    lambda_pre: int = param(LAMBDA_PRE)

    def check_population(self, lam: int) -> None:
        if self.lambda_pre < lam:
            raise KnitcapError(f"lambda_pre ({self.lambda_pre}) must be at least lambda ({lam})")


@dataclass(frozen=True)
class ReplaceSettings(Settings):
    """kNN replacement (§V (ii)): a fraction of each generation's rollouts replaced by the model."""

    name: ClassVar[str] = "replace"
    description: ClassVar[str] = "kNN replacement of a fraction of the rollouts"
    k: int = param(K)
    fraction: float = param(
        Param(
            "replace_fraction",
            float,
            1 / 3,
            "share of each generation's rollouts replaced by kNN predictions",
            0.0,
            1.0,
            high_open=True,
            display="1/3",
        )
    )


@dataclass(frozen=True)
class LQSettings(Settings):
    """pycma's lq-CMA-ES surrogate (Hansen 2019), a baseline none of the paper's."""

    name: ClassVar[str] = "lq"
    description: ClassVar[str] = "lq-CMA-ES (pycma's linear-quadratic model)"


@dataclass(frozen=True)
class FailureSettings(Settings):
    """The failure-structure learner (:mod:`knitcap.learn.surrogates.failure`)."""

    name: ClassVar[str] = "failure-structure"
    description: ClassVar[str] = "the failure-structure learner (beyond the paper)"
    window: float = param(
        Param(
            "failure_window",
            float,
            0.4,
            "g (rad): how far before theta_fail the cause of a failure may lie (local and window "
            "attribution; delay attribution learns it)",
            0.0,
            math.pi,
        )
    )
    margin: float = param(
        Param(
            "failure_margin",
            float,
            0.05,
            "m (rad): a candidate up to m above a failed path is predicted to fail too",
            0.0,
            PHI_MAX,
        )
    )
    trust: float = param(
        Param(
            "failure_trust",
            float,
            0.2,
            "d (rad): how far below the lowest safe height a candidate may go",
            0.0,
            PHI_MAX,
        )
    )
    pool: int = param(Param("failure_pool", int, 200, "candidates drawn per generation", 2, CANDIDATES_MAX))
    inject: int = param(
        Param(
            "failure_inject",
            int,
            2,
            "lowest safe paths injected per generation (delay attribution: per batch), 0, 1 or 2",
            0,
            2,
        )
    )
    sigma_cap: float = param(
        Param(
            "failure_sigma_cap",
            float,
            0.7,
            "sigma is kept at or below this fraction of sigma0",
            0.0,
            10.0,
            low_open=True,
        )
    )
    success_radius: float = param(
        Param(
            "failure_success_radius",
            float,
            0.05,
            "a candidate this close (rad, control space) to a known success gets its reward",
            0.0,
            10.0,
        )
    )
    grid: int = param(Param("failure_grid", int, 181, "theta samples of the learner's own grid", 3, 10_001))
    attribution: str = param(
        Param(
            "failure_attribution",
            str,
            "delay",
            "where a failure's cause is taken to lie: delay (where its path was below the safe envelope, "
            "weighted by the learnt delay distribution; credible labels; the default), or issue 9's rules "
            "local (below the envelope within the window g) or window (all of the window g)",
            choices=("delay", "local", "window"),
        )
    )
    mass: float = param(
        Param(
            "failure_mass",
            float,
            0.9,
            "delay attribution: a record binds where this share of its cause lies; its window is this "
            "quantile of the delay",
            0.5,
            1.0,
            high_open=True,
        )
    )
    delay_max: float = param(
        Param(
            "failure_delay_max",
            float,
            math.pi / 2,
            "delay attribution: the largest delay scale sigma (rad) the learner considers",
            0.0,
            math.pi,
            low_open=True,
            display="pi/2",
        )
    )
    outlier: float = param(
        Param(
            "failure_outlier",
            float,
            0.1,
            "delay attribution: the share of failure records the delay model lets be anything",
            0.0,
            1.0,
            high_open=True,
        )
    )
    copy_tol: float = param(
        Param(
            "failure_copy_tol",
            float,
            0.02,
            "delay attribution: paths this close (rad, sup norm) are one path, and their labels vote",
            0.0,
            PHI_MAX,
        )
    )
    exploit: int = param(
        Param(
            "failure_exploit",
            int,
            5,
            "delay attribution: copies of the latest credible success rolled out again (0: none); when "
            "mu of them succeed, the mean lands on it",
            0,
            LAMBDA_MAX,
        )
    )
    ladder: int = param(
        Param(
            "failure_ladder",
            int,
            7,
            "delay attribution: paths of the first generation that are the initial mean lowered step by step",
            0,
            LAMBDA_MAX,
        )
    )
    ladder_step: float = param(
        Param(
            "failure_ladder_step",
            float,
            0.15,
            "delay attribution: how much lower (rad) each path of the ladder is than the one before",
            0.0,
            PHI_MAX,
            low_open=True,
        )
    )
    bound_share: float = param(
        Param(
            "failure_bound_share",
            float,
            0.5,
            "delay attribution: a failure record's bound (its path + m) goes at most this share of the "
            "way from the failed path up to the safe envelope (0.5: halfway, a bisection; 1: up to the "
            "envelope)",
            0.0,
            1.0,
        )
    )
    objective: str = param(
        Param(
            "failure_objective",
            str,
            "band",
            "delay attribution: the injected path keeps closest to its bounds (hug), to the bounds "
            "where failure records set them and to the safe envelope elsewhere (band), or has the "
            "least phi_mean (mean, issue 9's)",
            choices=("hug", "band", "mean"),
        )
    )
    tail: str = param(
        Param(
            "failure_tail",
            str,
            "release",
            "delay attribution: the last stretch no claim shows safe has its envelope held at the last "
            "known height (hold) or at the lowest failure at the release there (release)",
            choices=("hold", "release"),
        )
    )
    tail_mass: float = param(
        Param(
            "failure_tail_mass",
            float,
            0.5,
            "delay attribution, release tail: the failures at the release fill the envelope up to pi "
            "minus this quantile of the delay",
            0.0,
            1.0,
            high_open=True,
        )
    )
    batches: int = param(
        Param(
            "failure_batches",
            int,
            3,
            "delay attribution: batches a generation is rolled out in, each planned from the ones before",
            1,
            LAMBDA_MAX,
        )
    )

    def check_population(self, lam: int) -> None:
        if self.pool < lam:
            raise KnitcapError(f"the pool ({self.pool}) must be at least lambda ({lam})")


SURROGATE_SETTINGS: dict[str, type[Settings]] = {
    s.name: s for s in (NoneSettings, PreselectSettings, ReplaceSettings, LQSettings, FailureSettings)
}
SURROGATES = tuple(SURROGATE_SETTINGS)
DEFAULT_SURROGATE = "preselect"
