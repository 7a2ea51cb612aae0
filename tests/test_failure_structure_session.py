"""Sessions with the failure-structure learner: reproducible from the seed, resumable from the store,
the injection reaches the rollouts, and the study reproduces the committed results."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from knitcap.learn import snapshot
from knitcap.learn.batched import FailureStep
from knitcap.learn.config import FailureSettings
from knitcap.learn.optimizer import ActiveCMA
from knitcap.learn.session import LearningSession, SessionConfig, rollout_seed
from knitcap.learn.surrogates.failure import FailureStructure
from knitcap.outcome import objective
from knitcap.policy.spline import Policy
from knitcap.store import Store
from knitcap.studies.learner_runs import learner_spec, run_session, summarize
from knitcap.studies.learners import Setting, ToyTask, run_toy_task, session_seed, setting_world
from knitcap.worlds.noisy import NoisyWorld
from knitcap.worlds.toy import ToyWorld

WORLD = ToyWorld()


def test_session_is_reproducible_from_its_seed_and_solves() -> None:
    spec = learner_spec("failure")
    a = run_session(spec, WORLD, 5)
    b = run_session(spec, WORLD, 5)
    assert (a.solved, a.rollouts, a.mean) == (b.solved, b.rollouts, b.mean)
    assert a.solved and a.rollouts <= 300
    c = run_session(spec, WORLD, 6)
    assert c.mean != a.mean


# Sessions of docs/results/learners-data/learners-sessions.csv (made by the study loop before it
# became a LearningSession; issue 9's learner, "failure" there then, is "failure-local" now):
# (group, learner, sigma_delay, noise, shape, session, rollouts to solve)
COMMITTED = [
    ("headline", "paper", 0.0, 0.0, "default", 0, 234.0),
    ("headline", "failure-local", None, 0.0, "default", 3, 63.0),
    ("headline", "failure-window", np.pi / 8, 0.0, "default", 1, 27.0),
    ("noise", "failure-local", None, 0.1, "default", 2, 126.0),
    ("shape", "paper", None, 0.0, "wavy", 0, 117.0),
]


def test_study_reproduces_the_committed_sessions() -> None:
    for group, learner, sd, noise, shape, i, expected in COMMITTED:
        st = Setting(group, learner, sd, noise, shape)
        got = run_toy_task(ToyTask(st, i, (session_seed(1, i),)))[0]
        assert np.array_equal(got, expected, equal_nan=True), (st.key, i, got, expected)


def _trace(store: Store, sid: int) -> list[tuple]:
    return [(r.rollout_index, r.gen, r.seed, tuple(r.controls), r.outcome, r.f) for r in store.rollouts(sid)]


def _with_learner(store: Store, cfg: SessionConfig) -> LearningSession:
    """A stored session of the failure-structure learner, its first generation run."""
    s = LearningSession.create(WORLD, cfg, store, world_name="toy")
    s.run(max_generations=1)
    return s


def test_resume_from_the_store_equals_uninterrupted(tmp_path: Path) -> None:
    cfg = SessionConfig(seed=8, surrogate="failure-structure", max_rollouts=60, stop_rule="budget")
    ref_store = Store(tmp_path / "ref.sqlite")
    ref = _with_learner(ref_store, cfg)
    ref.run()
    reference = _trace(ref_store, ref.id)
    store = Store(tmp_path / "cut.sqlite")
    s = _with_learner(store, cfg)
    sid = s.id
    rng = np.random.default_rng(1)
    while not s.finished:
        for _ in range(int(rng.integers(1, 8))):
            cands = s.next_candidates()
            if not cands:
                break
            c = cands[int(rng.integers(len(cands)))]
            s.report(c.rollout_id, WORLD.rollout(c.policy, seed=c.seed))
        s = LearningSession.resume(store, sid, world=WORLD)
        assert isinstance(s.surrogate, FailureStructure)
    assert _trace(store, sid) == reference
    assert s.result().mean == ref.result().mean
    _, a = snapshot.decode(store.latest_snapshot(sid)[1], cfg)
    _, b = snapshot.decode(ref_store.latest_snapshot(ref.id)[1], cfg)
    assert a.model.size == b.model.size and np.array_equal(a.model.envelope, b.model.envelope)
    store.close()
    ref_store.close()


def test_injected_lowest_safe_path_is_rolled_out_first() -> None:
    """Issue 9's rules: the lowest safe path(s) come first in every generation but the first."""
    seed = 4
    sur = FailureStructure(FailureSettings(attribution="local"))
    cfg = SessionConfig(seed=seed)
    opt = ActiveCMA(cfg.initial_mean(), cfg.sigma0, seed=11)
    planned = 0
    for gen in range(3):
        expected = sur.injections(opt.dim)
        coro = sur.generation(opt, 300)
        xs = next(coro)
        assert len(xs) == opt.popsize
        if gen == 0:
            assert expected == []
        else:
            assert 1 <= len(expected) <= 2
            for x, e in zip(xs[: len(expected)], expected, strict=True):
                assert np.allclose(x, e, atol=1e-9)
        outs = WORLD.rollout_batch(
            [Policy(x) for x in xs], [rollout_seed(seed, planned + i) for i in range(len(xs))]
        )
        planned += len(xs)
        sur.observe_outcomes(xs, outs)
        try:
            coro.send([objective(o) for o in outs])
        except StopIteration as stop:
            assert stop.value.told
        assert opt.sigma <= 0.7 * np.pi / 8 + 1e-12


def test_outcomes_and_recovered_outcomes_give_the_same_session() -> None:
    class NoOutcomes(FailureStructure):
        def observe_outcomes(self, xs, outcomes):  # the session without the extension
            pass

    results = []
    for sur in (FailureStructure(), NoOutcomes()):
        s = LearningSession.create(WORLD, SessionConfig(seed=9, surrogate="failure-structure"))
        s.loop.surrogate = sur
        results.append(s.run())
    assert (results[0].solved, results[0].rollouts) == (results[1].solved, results[1].rollouts)


def test_batched_step_solves_toy_sessions() -> None:
    from knitcap.learn.batched import run_sessions
    from knitcap.worlds.toy_batched import BatchedToy

    seeds = list(range(6))
    cfg = SessionConfig(surrogate="failure-structure")
    res = run_sessions(cfg, seeds, BatchedToy(WORLD))
    s = summarize(res)
    assert s["solved_300"] >= 0.5
    again = run_sessions(SessionConfig(surrogate="none"), seeds, BatchedToy(WORLD), step=FailureStep())
    assert np.array_equal(res, again, equal_nan=True)


def test_label_noise_rate_and_shapes() -> None:
    world = NoisyWorld(WORLD, 0.2, mode="false-failure")
    x = np.full(6, 1.3)  # a path above the tube: fails at the end unless the label lies
    outs = world.rollout_batch([Policy(x)] * 400, list(range(400)))
    lies = sum(o.details.get("noise", False) for o in outs)
    assert 50 <= lies <= 110
    assert all(o.label == "failed" for o in outs)
    assert setting_world("narrow").geometry.half_width == 0.12
