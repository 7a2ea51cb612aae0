"""The learning loop: one generation after another of a surrogate strategy on Active-CMA-ES (§V).

:class:`GenerationLoop` is the state machine every driver of a session shares (the
:class:`~knitcap.learn.session.LearningSession` with or without a store, hence the studies and the
console): it opens a generation (the strategy's generator), hands out the planned rollouts
(:class:`Candidate`), takes their outcomes one at a time in any order, sends the batch's f-values
(eqs. 5, 6) to the strategy once the batch is complete, and closes the generation with the stop
rule. It knows nothing of stores, threads or worlds: persistence goes through a
:class:`Recorder` (the default, :class:`MemoryRecorder`, only numbers the rollouts), and the
success region through an optional ``oracle``.

Stop rules (checked after each told generation, :func:`stop_decision`): ``success-region``, the
toy's rule of §VII-B (the optimizer's mean, mapped into the box, lies in the world's success
region); ``majority``, the robot's rule (more than half of a generation's real rollouts successful
or perfect); always the budget of real rollouts (the last generation is cut at the budget);
``budget`` alone runs to the budget. The batched engine (:mod:`knitcap.learn.batched`) applies
the same rules to many sessions at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from knitcap import seeds
from knitcap.errors import KnitcapError, StoreError
from knitcap.learn.config import SessionConfig
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.surrogates import GenerationResult, Surrogate
from knitcap.outcome import Outcome, objective
from knitcap.policy.spline import Policy

FloatArray = NDArray[np.float64]


REPLAY_RTOL = 1e-9
"""How far a replayed candidate may lie from the stored rollout it stands for (:func:`replay_deviation`).

A resume rebuilds the strategy from the last told generation's snapshot and asks it again for the
open generation; the stored rollouts of that generation must come out again. On the machine that
wrote the store they do, bit for bit. On another machine, with the same cma and NumPy, they need
not: the fixture store of ``tests/test_store_compat.py`` (written on 14 Dec 2026) replays within
1e-14 on an AMD EPYC, most likely because the floating-point kernels that OpenBLAS and NumPy choose
per CPU round differently (not shown). A different candidate (another strategy, configuration or
library version) lies about sigma away: sigma0 is pi/8, and a session whose sigma has shrunk below
1e-6 has long converged. 1e-9 keeps both cases orders of magnitude from the bound. The stored
controls are kept (they are what was rolled out); the strategy is told its own candidates, which
are its archive's."""


def replay_deviation(stored: FloatArray, replayed: FloatArray) -> float:
    """max_i |stored_i - replayed_i| / (1 + |stored_i|): the relative rounding difference of two
    candidates in the box (radians of about 1); inf if their shapes differ or either is not finite."""
    a, b = np.asarray(stored, dtype=float), np.asarray(replayed, dtype=float)
    if a.shape != b.shape or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return math.inf
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(a))))


@dataclass(frozen=True)
class Candidate:
    """A planned real rollout: roll out ``policy`` with ``seed`` and report under ``rollout_id``."""

    rollout_id: int
    generation: int
    batch: int
    position: int
    rollout_index: int
    seed: int
    controls: FloatArray

    @property
    def policy(self) -> Policy:
        return Policy(self.controls)


@dataclass
class Slot:
    """A candidate of the open batch and, once reported, its f, label and outcome."""

    cand: Candidate
    f: float | None = None
    label: str | None = None
    outcome: Outcome | None = None


class Recorder(Protocol):
    """Where a loop's events go (a store, or nowhere)."""

    def plan(self, rows: list[dict[str, Any]]) -> list[int]:
        """New pending rollouts (gen, batch, pos, rollout_index, seed, controls): their ids."""
        ...

    def reported(self, rollout_id: int, outcome: Outcome, f: float, started_at: str | None) -> None:
        """One rollout's outcome (before the loop goes on)."""
        ...

    def generation_ended(
        self,
        gen: int,
        record: dict[str, Any],
        finish: dict[str, Any] | None,
        snapshot: Callable[[], bytes] | None,
    ) -> None:
        """The end of generation ``gen``; ``snapshot()`` gives the engine state when it was told."""
        ...


class MemoryRecorder:
    """Numbers the rollouts 1, 2, ... and keeps nothing else."""

    def __init__(self) -> None:
        self._next = 1

    def plan(self, rows: list[dict[str, Any]]) -> list[int]:
        ids = list(range(self._next, self._next + len(rows)))
        self._next += len(rows)
        return ids

    def reported(self, rollout_id: int, outcome: Outcome, f: float, started_at: str | None) -> None:
        return None

    def generation_ended(
        self,
        gen: int,
        record: dict[str, Any],
        finish: dict[str, Any] | None,
        snapshot: Callable[[], bytes] | None,
    ) -> None:
        return None


def stop_decision(
    rule: str,
    *,
    told: bool,
    in_region: Callable[[], bool] | None,
    labels: list[str],
    planned: int,
    budget: int,
) -> tuple[str | None, bool]:
    """(stop reason or None, solved) after a generation (module docstring)."""
    if not told:
        return "budget", False
    if rule == "success-region" and in_region is not None and in_region():
        return "success-region", True
    if rule == "majority" and sum(lbl != "failed" for lbl in labels) * 2 > len(labels):
        return "majority", True
    if planned >= budget:
        return "budget", False
    return None, False


@dataclass
class LoopState:
    """The counters of a loop (restored from the store by a resume)."""

    done_gen: int = 0
    n_planned: int = 0
    n_done: int = 0
    finished: bool = False
    solved: bool = False
    stop_reason: str | None = None
    best_f: float | None = None
    best_controls: list[float] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)


class GenerationLoop:
    """The loop of the module docstring for one session."""

    def __init__(
        self,
        config: SessionConfig,
        optimizer: ActiveCMA,
        surrogate: Surrogate,
        *,
        stop_rule: str,
        oracle: Callable[[FloatArray], bool] | None = None,
        recorder: Recorder | None = None,
        snapshot: Callable[[], bytes] | None = None,
        state: LoopState | None = None,
        replay: dict[tuple[int, int], Any] | None = None,
        label: str = "session",
    ) -> None:
        self.config = config
        self.optimizer = optimizer
        self.surrogate = surrogate
        self.stop_rule = stop_rule
        self.oracle = oracle
        self.recorder: Recorder = recorder if recorder is not None else MemoryRecorder()
        self.snapshot = snapshot
        self.state = state if state is not None else LoopState()
        self._replay = dict(replay or {})
        self._label = label
        self._batch_no = -1
        self._batch: list[Slot] = []
        self._coro: Any = None
        self._gen_labels: list[str] = []
        self.replayed = 0
        """Stored rollouts matched by the replay of a resume."""
        self.replay_max_deviation = 0.0
        """The largest :func:`replay_deviation` among them (0.0 where the replay was bit-exact)."""

    # -- bookkeeping ------------------------------------------------------------------------------
    def absorb(self, f: float | None, controls: Any) -> None:
        """Count a finished real rollout (and keep the best f)."""
        if f is None:
            return
        st = self.state
        st.n_done += 1
        if st.best_f is None or f < st.best_f:
            st.best_f = float(f)
            st.best_controls = [float(c) for c in controls]

    # -- the step API -----------------------------------------------------------------------------
    def pending(self) -> list[Candidate]:
        """The planned rollouts not yet reported (planning the next batch if needed); [] when
        the session is finished."""
        self.pump()
        return [s.cand for s in self._batch if s.f is None] if not self.state.finished else []

    def report(self, rollout_id: int, outcome: Outcome, started_at: str | None = None) -> float:
        """Report the outcome of a pending rollout (recorded before this returns); returns f."""
        if self.state.finished:
            raise KnitcapError(f"{self._label} is finished")
        self.pump()
        slot = next((s for s in self._batch if s.cand.rollout_id == rollout_id and s.f is None), None)
        if slot is None:
            raise KnitcapError(f"rollout {rollout_id} is not a pending rollout of {self._label}")
        f = objective(outcome, self.config.c_contact)
        self.recorder.reported(rollout_id, outcome, f, started_at)
        slot.f, slot.label, slot.outcome = f, outcome.label, outcome
        self.absorb(f, slot.cand.controls)
        self._gen_labels.append(outcome.label)
        self.pump()
        return f

    def pump(self) -> None:
        """Advance as far as the reported outcomes allow."""
        while not self.state.finished:
            if self._coro is None:
                self._begin_generation()
                continue
            if any(s.f is None for s in self._batch):
                return
            values = [float(s.f) for s in self._batch]  # type: ignore[arg-type]
            outcomes = [s.outcome for s in self._batch]
            if all(o is not None for o in outcomes):
                self.surrogate.observe_outcomes([s.cand.controls for s in self._batch], outcomes)  # type: ignore[arg-type]
            try:
                xs = self._coro.send(values)
            except StopIteration as stop:
                self._end_generation(stop.value)
                continue
            self._open_batch(xs)

    # -- generations ------------------------------------------------------------------------------
    def _begin_generation(self) -> None:
        self._batch_no = -1
        self._gen_labels = []
        budget = self.config.max_rollouts - self.state.n_planned
        self._coro = self.surrogate.generation(self.optimizer, budget)
        self._open_batch(next(self._coro))

    def _open_batch(self, xs: list[FloatArray]) -> None:
        self._batch_no += 1
        st = self.state
        gen = st.done_gen + 1
        slots: list[Slot] = []
        new_rows: list[dict[str, Any]] = []
        for pos, x in enumerate(xs):
            index = st.n_planned + pos
            seed = seeds.rollout_seed(self.config.seed, index)
            stored = self._replay.pop((self._batch_no, pos), None)
            if stored is not None:
                kept = np.asarray(stored.controls, dtype=float)
                deviation = replay_deviation(kept, x)
                if stored.rollout_index != index or stored.seed != seed or not deviation <= REPLAY_RTOL:
                    raise StoreError(
                        f"{self._label} cannot be resumed: rollout {stored.id} differs from the replayed "
                        f"generation (relative deviation {deviation:.3g} > {REPLAY_RTOL:g}; another knitcap, "
                        "cma or numpy version?)"
                    )
                self.replay_max_deviation = max(self.replay_max_deviation, deviation)
                self.replayed += 1
                slot = Slot(Candidate(stored.id, gen, self._batch_no, pos, index, seed, kept.copy()))
                if stored.status == "done":
                    slot.f, slot.label = float(stored.f), stored.outcome
                    slot.outcome = Outcome(
                        stored.outcome, float(stored.phi_mean), stored.theta_fail, dict(stored.details or {})
                    )
                    self.absorb(slot.f, kept)
                    self._gen_labels.append(stored.outcome)
                slots.append(slot)
            else:
                if slots:
                    raise StoreError(
                        f"{self._label}: the stored batch {self._batch_no} of generation {gen} is incomplete"
                    )
                new_rows.append(
                    {
                        "gen": gen,
                        "batch": self._batch_no,
                        "pos": pos,
                        "rollout_index": index,
                        "seed": seed,
                        "controls": x,
                    }
                )
        if new_rows:
            if self._replay:
                raise StoreError(
                    f"{self._label}: stored rollouts of generation {gen} do not match the replay"
                )
            ids = self.recorder.plan(new_rows)
            for rid, r in zip(ids, new_rows, strict=True):
                slots.append(
                    Slot(
                        Candidate(
                            rid,
                            gen,
                            r["batch"],
                            r["pos"],
                            r["rollout_index"],
                            r["seed"],
                            np.array(r["controls"], dtype=float),
                        )
                    )
                )
        st.n_planned += len(xs)
        self._batch = slots

    def _end_generation(self, res: GenerationResult) -> None:
        st = self.state
        gen = st.done_gen + 1
        opt = self.optimizer
        mean = opt.mean_in_box()
        oracle = self.oracle
        reason, solved = stop_decision(
            self.stop_rule,
            told=res.told,
            in_region=None if oracle is None else (lambda: bool(oracle(mean))),
            labels=self._gen_labels,
            planned=st.n_planned,
            budget=self.config.max_rollouts,
        )
        st.done_gen = gen
        self._coro = None
        self._batch = []
        self._replay = {}
        record = {
            "gen": gen,
            "told": res.told,
            "mean": mean.tolist(),
            "sigma": opt.sigma,
            "told_f": res.told_f,
            "n_real": res.n_real,
            "n_model": res.n_model,
            "info": res.info,
        }
        finish: dict[str, Any] | None = None
        if reason is not None:
            st.finished, st.solved, st.stop_reason = True, solved, reason
            finish = {"stop_reason": reason, "solved": solved}
        self.recorder.generation_ended(gen, record, finish, self.snapshot if res.told else None)
        st.history.append(record)
