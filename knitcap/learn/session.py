"""A learning session: Active-CMA-ES with a surrogate in a world, crash-safe (paper §V, §VII).

A :class:`LearningSession` joins a world (through the protocols of :mod:`knitcap.contract`:
``World.rollout``, and where the world keeps them ``BatchWorld.rollout_batch``,
``SuccessOracle.in_success_region``, ``Describable.describe``), the policy space (N control points
in [0, pi/2]), the optimizer (:class:`~knitcap.learn.optimizer.ActiveCMA`), a surrogate strategy
(:mod:`knitcap.learn.surrogates`), the stop rules and the generations of
:class:`~knitcap.learn.loop.GenerationLoop`, and an optional :class:`~knitcap.store.Store` (every
rollout committed before the next one starts). It imports no world.

Two ways to drive it:

* ``session.run(pace=...)`` rolls out every candidate in the world until a stop rule fires;
* the step API, for a human who labels rollouts one at a time (the operator's console):
  ``session.next_candidates()`` lists the planned rollouts not yet reported (their ids, control
  points and seeds), and ``session.report(rollout_id, outcome)`` reports one. Candidates are
  stored as pending rollouts when they are planned, and each report is committed before it
  returns, so a crash between any two calls loses nothing.

Stop rules: those of :mod:`knitcap.learn.loop`; ``auto`` picks ``success-region`` when the
world is a :class:`~knitcap.contract.SuccessOracle`, else ``majority``.

Resuming (:meth:`LearningSession.resume`) loads the engine snapshot (optimizer and surrogate,
with every random state; :mod:`knitcap.learn.snapshot`) of the last told generation, asks again,
and replays the stored rollouts of the unfinished generation instead of running them again, so a
resumed session draws exactly the samples an uninterrupted one would have. The seed of each
rollout is derived from the session seed and the rollout's index (:mod:`knitcap.seeds`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap import seeds
from knitcap.contract import BatchWorld, Describable, SuccessOracle
from knitcap.errors import KnitcapError, StoreError
from knitcap.learn import snapshot
from knitcap.learn.config import STOP_RULES, SessionConfig
from knitcap.learn.loop import Candidate, GenerationLoop, LoopState
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.surrogates import Surrogate, make_surrogate
from knitcap.outcome import Outcome

FloatArray = NDArray[np.float64]
rollout_seed = seeds.rollout_seed
__all__ = ["STOP_RULES", "Candidate", "LearningSession", "SessionConfig", "SessionResult", "rollout_seed"]


@dataclass(frozen=True)
class SessionResult:
    """The state of a session: the JSON of ``knitcap learn --json`` is :meth:`to_json`."""

    session: int | None
    solved: bool
    finished: bool
    stop_reason: str | None
    rollouts: int
    generations: int
    mean: list[float]
    best_f: float | None
    best_controls: list[float] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "session": self.session,
            "solved": self.solved,
            "rollouts": self.rollouts,
            "mean": self.mean,
            "best_f": self.best_f,
        }


class _StoreRecorder:
    """The loop's events into the session store: each one committed before the loop goes on."""

    def __init__(self, session: LearningSession) -> None:
        self.session = session

    def plan(self, rows: list[dict[str, Any]]) -> list[int]:
        return self.session.store.add_rollouts(self.session.id, rows)

    def reported(self, rollout_id: int, outcome: Outcome, f: float, started_at: str | None) -> None:
        from knitcap.store import now

        self.session.store.record_outcome(
            rollout_id, outcome=outcome.to_dict(), f=f, started_at=started_at, finished_at=now()
        )

    def generation_ended(
        self,
        gen: int,
        record: dict[str, Any],
        finish: dict[str, Any] | None,
        snapshot: Callable[[], bytes] | None,
    ) -> None:
        if finish is not None:
            finish = {**finish, "result": self.session.result().to_json()}
        self.session.store.end_generation(
            self.session.id,
            gen,
            finish=finish,
            snapshot=None if snapshot is None else snapshot(),
            **{k: v for k, v in record.items() if k != "gen"},
        )


def resolve_stop_rule(rule: str, world: Any) -> str:
    """``auto`` as the world allows (module docstring); success-region only for an oracle."""
    oracle = isinstance(world, SuccessOracle)
    if rule == "auto":
        return "success-region" if oracle else "majority"
    if rule == "success-region" and not oracle:
        raise KnitcapError(
            "the success-region stop rule needs a world that knows its success region (the toy)"
        )
    return rule


class LearningSession:
    """See the module docstring. Build with :meth:`create` or :meth:`resume`."""

    def __init__(self, world: Any, config: SessionConfig, store: Any, sid: int | None) -> None:
        # use create() or resume()
        self.world = world
        self.config = config
        self.store = store
        self.id = sid
        self.stop_rule = "budget"
        self.loop: GenerationLoop | None = None
        self._lock = threading.RLock()  # a web server may call the step API from several threads

    def _make_loop(
        self,
        opt: ActiveCMA,
        surrogate: Surrogate,
        state: LoopState | None = None,
        replay: dict[tuple[int, int], Any] | None = None,
    ) -> GenerationLoop:
        world = self.world
        loop = GenerationLoop(
            self.config,
            opt,
            surrogate,
            stop_rule=self.stop_rule,
            oracle=world.in_success_region if isinstance(world, SuccessOracle) else None,
            recorder=_StoreRecorder(self) if self.store is not None else None,
            snapshot=lambda: snapshot.encode(opt, surrogate),
            state=state,
            replay=replay,
            label=f"session {self.id}",
        )
        self.loop = loop
        return loop

    # -- construction -----------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        world: Any,
        config: SessionConfig | None = None,
        store: Any = None,
        *,
        world_name: str | None = None,
        world_params: dict[str, Any] | None = None,
    ) -> LearningSession:
        """A new session (stored in ``store`` if given). ``world_name`` and ``world_params`` (JSON)
        are stored so that the caller can rebuild the world for :meth:`resume`
        (``knitcap.worlds.make_world(world_name, **world_params)``)."""
        cfg = config if config is not None else SessionConfig()
        self = cls(world, cfg, store, None)
        self.stop_rule = resolve_stop_rule(cfg.stop_rule, world)
        opt = ActiveCMA(
            cfg.initial_mean(), cfg.sigma0, seed=seeds.optimizer_seed(cfg.seed), popsize=cfg.popsize
        )
        surrogate = make_surrogate(cfg.surrogate, c_contact=cfg.c_contact)
        if store is not None:
            import cma

            name = world_name if world_name is not None else getattr(world, "name", type(world).__name__)
            details = world.describe() if isinstance(world, Describable) else {}
            stored_cfg = cfg.to_dict()
            stored_cfg["stop_rule"] = self.stop_rule
            stored_cfg["x0"] = opt.mean_in_box().tolist()
            stored_cfg["versions"] = {"cma": cma.__version__, "numpy": np.__version__}
            self.id = store.create_session(
                world=name,
                world_params=dict(world_params or {}),
                world_details=details,
                config=stored_cfg,
                initial={
                    "snapshot": snapshot.encode(opt, surrogate),
                    "mean": opt.mean_in_box().tolist(),
                    "sigma": opt.sigma,
                },
            )
        self._make_loop(opt, surrogate)
        return self

    @classmethod
    def resume(cls, store: Any, ref: int | str, world: Any = None) -> LearningSession:
        """Continue session ``ref`` (an id or "latest") of ``store`` in ``world``: the stored
        session's world, rebuilt by the caller (``knitcap.worlds.make_world(record.world,
        **record.world_params)``: learn does not know the worlds). Without a world the session
        can be inspected and stepped through :meth:`next_candidates`/:meth:`report` but not
        :meth:`run`."""
        sid = store.resolve(ref)
        rec = store.session(sid)
        config = SessionConfig.from_dict(rec.config)
        self = cls(world, config, store, sid)
        self.stop_rule = str(rec.config.get("stop_rule", "budget"))
        gen, blob = store.latest_snapshot(sid)
        try:
            opt, surrogate = snapshot.decode(blob, config)
        except StoreError as exc:
            raise StoreError(f"session {sid}, generation {gen}: {exc}") from None
        state = LoopState(done_gen=gen, history=[asdict(g) for g in store.generations(sid) if g.gen > 0])
        loop = self._make_loop(opt, surrogate, state)
        replay: dict[tuple[int, int], Any] = {}
        for r in store.rollouts(sid):
            if r.gen <= gen:
                state.n_planned += 1
                if r.status == "done":
                    loop.absorb(r.f, r.controls)
            elif r.gen == gen + 1:
                replay[(r.batch, r.pos)] = r
            else:
                raise StoreError(
                    f"session {sid}: rollout {r.id} belongs to generation {r.gen}, but generation "
                    f"{gen + 1} is the open one"
                )
        if rec.finished:
            state.finished, state.solved, state.stop_reason = True, rec.solved, rec.stop_reason
            for r in replay.values():  # the budget cut the last generation short
                loop.absorb(r.f, r.controls)
            state.done_gen = max([gen, *(h["gen"] for h in state.history)])
        else:
            loop._replay = replay
            loop.pump()  # replay the stored part of the open generation
        return self

    # -- state ------------------------------------------------------------------------------------
    @property
    def _loop(self) -> GenerationLoop:
        assert self.loop is not None
        return self.loop

    @property
    def optimizer(self) -> ActiveCMA:
        return self._loop.optimizer

    @property
    def surrogate(self) -> Surrogate:
        return self._loop.surrogate

    @property
    def finished(self) -> bool:
        return self._loop.state.finished

    @property
    def solved(self) -> bool:
        return self._loop.state.solved

    @property
    def stop_reason(self) -> str | None:
        return self._loop.state.stop_reason

    @property
    def replay_deviation(self) -> float:
        """How far the resume's replay of the open generation lay from its stored rollouts
        (:func:`knitcap.learn.loop.replay_deviation`, at most ``REPLAY_RTOL``): 0.0 where it was
        bit-exact, as on the machine that wrote the store, and for a new session."""
        return self._loop.replay_max_deviation

    @property
    def replay_note(self) -> str | None:
        """One line for the operator where the resume's replay was not bit-exact (None where it was):
        what ``knitcap learn --resume`` prints and the console's message adds."""
        if self.replay_deviation <= 0.0:
            return None
        return (
            f"its open generation replayed within a relative {self.replay_deviation:.2g} of the stored "
            "controls, not bit for bit (a store written on another machine?); the stored controls are kept"
        )

    @property
    def n_rollouts(self) -> int:
        """Real rollouts reported so far."""
        return self._loop.state.n_done

    @property
    def generation(self) -> int:
        """Told generations so far."""
        return self._loop.state.done_gen

    @property
    def mean(self) -> FloatArray:
        """The optimizer's mean mapped into the box: the current policy."""
        return self.optimizer.mean_in_box()

    def result(self) -> SessionResult:
        st = self._loop.state
        return SessionResult(
            session=self.id,
            solved=st.solved,
            finished=st.finished,
            stop_reason=st.stop_reason,
            rollouts=st.n_done,
            generations=st.done_gen,
            mean=self.mean.tolist(),
            best_f=st.best_f,
            best_controls=st.best_controls,
            history=list(st.history),
        )

    # -- step API ---------------------------------------------------------------------------------
    def next_candidates(self) -> list[Candidate]:
        """The planned rollouts not yet reported (planning the next batch if needed); [] when the
        session is finished."""
        with self._lock:
            return self._loop.pending()

    def report(self, rollout_id: int, outcome: Outcome, *, started_at: str | None = None) -> float:
        """Report the outcome of a pending rollout; stored before this returns. Returns f."""
        with self._lock:
            return self._loop.report(rollout_id, outcome, started_at)

    # -- run loop ---------------------------------------------------------------------------------
    def run(
        self,
        *,
        pace: float = 0.0,
        progress: Callable[[LearningSession], None] | None = None,
        max_generations: int | None = None,
    ) -> SessionResult:
        """Roll out candidates in the world until a stop rule fires (or ``max_generations`` more
        generations are told). ``pace`` seconds are waited per rollout (a rehearsal of a robot
        session); without pace, a :class:`~knitcap.contract.BatchWorld`'s ``rollout_batch`` is used."""
        if self.world is None:
            raise KnitcapError("this session has no world to roll out in")
        if not (math.isfinite(pace) and pace >= 0):
            raise KnitcapError(f"pace must be >= 0 seconds, got {pace}")
        from knitcap.store import now

        batched = pace == 0 and isinstance(self.world, BatchWorld)
        stop_at = None if max_generations is None else self.generation + int(max_generations)
        while not self.finished and (stop_at is None or self.generation < stop_at):
            cands = self.next_candidates()
            if not cands:
                break
            if batched and len(cands) > 1:
                t0 = now()
                outcomes = self.world.rollout_batch([c.policy for c in cands], [c.seed for c in cands])
                for c, o in zip(cands, outcomes, strict=True):
                    self.report(c.rollout_id, o, started_at=t0)
                    if progress is not None:
                        progress(self)
            else:
                for c in cands:
                    t0 = now()
                    o = self.world.rollout(c.policy, seed=c.seed)
                    if pace:
                        time.sleep(pace)
                    self.report(c.rollout_id, o, started_at=t0)
                    if progress is not None:
                        progress(self)
        return self.result()
