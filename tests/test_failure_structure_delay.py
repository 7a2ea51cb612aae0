"""The failure-structure learner's delay attribution (issue 16): the delay posterior against direct
integration, the credibility of claims, the causes, the batch plan, and sessions: the mean lands
on a credible success, resumes are bit-exact, and the batched mirror plans what the strategy plans."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from knitcap.learn.config import FailureSettings, SessionConfig, SurrogateSpec
from knitcap.learn.session import LearningSession
from knitcap.learn.surrogates.failure_delay import DelayPosterior
from knitcap.learn.surrogates.failure_evidence import EvidenceModel
from knitcap.learn.surrogates.failure_plan import GenerationState, batch_sizes, ladder, plan_batch
from knitcap.policy.spline import PHI_MAX, Policy
from knitcap.store import Store
from knitcap.worlds.toy import ToyGeometry, ToyWorld, minimax_fit

PI = math.pi
WORLD = ToyWorld()


# -- the delay posterior ---------------------------------------------------------------------------------
def test_delay_posterior_recovers_sigma_and_is_a_density() -> None:
    rng = np.random.default_rng(3)
    d = DelayPosterior(outlier=0.0)
    w0 = d.weights.copy()
    d.update([])
    assert np.allclose(d.weights, w0) and np.isclose(w0.sum(), 1)
    for sigma in (0.1, 0.3, 0.6):
        u = np.abs(rng.normal(0, sigma, 300))
        d.update(u)
        mle = math.sqrt(np.mean(u**2))  # the half-normal's maximum-likelihood sigma
        assert abs(d.mean_sigma - mle) < 0.1 * sigma + 0.025
        total, _ = integrate.quad(lambda x: float(d.pdf(x)), 0, np.inf, limit=200)
        assert total == pytest.approx(1.0, abs=1e-6)
        for q in (0.5, 0.9):
            cdf, _ = integrate.quad(lambda x: float(d.pdf(x)), 0, d.quantile(q), limit=200)
            assert cdf == pytest.approx(q, abs=3e-3)
    one = DelayPosterior(sigma_max=0.5, outlier=0.0, size=1)  # a single sigma: scipy's half-normal
    x = np.linspace(0, 2, 9)
    assert np.allclose(one.pdf(x), stats.halfnorm(scale=0.5).pdf(x))
    assert one.quantile(0.9) == pytest.approx(stats.halfnorm(scale=0.5).ppf(0.9), abs=2e-3)
    assert float(one.pdf(-0.1)) == 0.0


def test_outliers_do_not_drag_sigma() -> None:
    rng = np.random.default_rng(5)
    u = np.r_[np.abs(rng.normal(0, 0.1, 90)), rng.uniform(0, PI, 10)]
    robust, naive = DelayPosterior(outlier=0.1), DelayPosterior(outlier=0.0)
    robust.update(u)
    naive.update(u)
    assert robust.mean_sigma < 0.16 < naive.mean_sigma


# -- the evidence model ---------------------------------------------------------------------------------
def _model(**kw: object) -> EvidenceModel:
    return EvidenceModel(6, replace(FailureSettings(), **kw))


def _flat(h: float) -> np.ndarray:
    return np.full(6, h)


def test_a_lying_success_is_outvoted_and_copies_vote() -> None:
    m = _model()
    m.add(_flat(1.2), "failed", PI, 0.0)  # safe, too high
    for tf in (1.0, 2.0):
        m.add(_flat(0.6), "failed", tf, 0.0)  # too low, twice
    m.add(_flat(0.5), "successful", None, -10.0)  # below both failures: a lie
    assert m.successes() == []
    assert np.nanmin(m.filled()) == pytest.approx(1.2)
    # the same path rolled out five times: four successes outvote one failure, and the reverse
    for label, expect in (("successful", True), ("failed", False)):
        v = _model()
        x = _flat(0.9)
        for i in range(5):
            lab = label if i else ("failed" if label == "successful" else "successful")
            v.add(x, lab, 1.5 if lab == "failed" else None, 0.0)
        assert (len(v.successes()) > 0) is expect


def test_failures_at_the_release_are_anchors() -> None:
    m = _model()
    m.add(_flat(0.8), "failed", PI, 0.0)  # reported at the release: safe from below
    m.add(_flat(0.9), "failed", 1.0, 0.0)  # above a safe path over its window: refuted
    m.refresh()
    assert not m.credible[1] and not m.cause


def test_causes_follow_the_delay_density_and_bounds_stop_at_the_envelope() -> None:
    m = _model()
    m.add(_flat(1.2), "failed", PI, 0.0)
    x = np.array([1.0, 0.9, 0.7, 0.7, 0.9, 1.0])
    m.add(x, "failed", 2.0, 0.0)
    m.refresh()
    sel, w, binds = m.cause[1]
    dens = m.delay.pdf(np.maximum(2.0 - m.theta[sel], 0.0))
    assert np.allclose(w, dens / dens.sum())
    assert np.all(m.paths[1][sel] < m.envelope[sel]) and w[binds].sum() >= 0.9 - 1e-12
    lb = m.lower_bounds()
    assert np.all(lb[sel[binds]] <= m.envelope[sel[binds]] + 1e-12)  # held at the envelope
    assert np.all(lb[sel[binds]] >= np.minimum(m.paths[1][sel[binds]] + 0.05, m.envelope[sel[binds]]) - 1e-12)
    # a candidate at or below the failed path on its whole cause fails at its theta_fail
    f_low, f_high = m.predict(np.stack([x - 0.02, _flat(1.15)]), trust=1.0)
    assert f_low == pytest.approx(0.1 * m.path(x - 0.02)[0].mean() - 0.9 * 2.0)
    assert f_high == pytest.approx(0.1 * 1.15 - 0.9 * PI)


def test_the_band_objective_keeps_close_to_the_tight_bounds() -> None:
    """``band`` (failure_lp): the reference is the bound where a record lifts it, E elsewhere, and
    its path is the best for that worst case: no worse than the ``hug`` path, which pays for the
    loose rows (E - trust) and rises over the tight ones."""
    from knitcap.learn.surrogates.failure_lp import lowest_safe_path

    m = _model()
    m.add(_flat(1.2), "failed", PI, 0.0)
    m.add(np.array([1.15, 1.1, 0.95, 0.95, 1.1, 1.15]), "failed", 2.0, 0.0)
    lb, ref = m.bounds()
    env, d = m.filled(), m.params.trust
    tight = lb > env - d + 1e-12
    assert tight.any() and (~tight).any()
    assert np.allclose(ref[tight], lb[tight]) and np.allclose(ref[~tight], env[~tight])
    assert np.array_equal(lb, m.lower_bounds())

    def worst(x: np.ndarray) -> float:
        return float(np.max(m.path(x)[0] - ref))

    band = lowest_safe_path(m, objective="band")
    hug = lowest_safe_path(m, objective="hug")
    assert np.all(m.path(band)[0] >= lb - 1e-7) and np.all(m.path(hug)[0] >= lb - 1e-7)
    assert worst(band) <= worst(hug) + 1e-7
    # the brute-force check of optimality: no random feasible point of the box does better
    rng = np.random.default_rng(0)
    cands = np.clip(band + rng.normal(0.0, 0.05, (4000, 6)), 0.0, PHI_MAX)
    paths = m.path(cands)
    ok = np.all(paths >= lb - 1e-9, axis=1)
    score = np.max(paths - ref, axis=1) + 0.05 * (cands @ m.basis.mean(axis=0))
    assert ok.any() and score[ok].min() >= worst(band) + 0.05 * float(band @ m.basis.mean(axis=0)) - 1e-7


def test_the_release_tail_fills_the_unknown_stretch_with_weak_claims() -> None:
    """``tail = release``: where no claim shows a path safe (the end, after failures at the
    release), E is filled at the lowest failure at the release there, up to pi - the delay's
    median, not held at the last known height; the causes do not change."""
    low_tail = np.array([1.2, 1.2, 1.2, 1.0, 0.7, 0.6])
    hold, release = _model(tail="hold"), _model(tail="release")
    for m in (hold, release):
        m.add(_flat(1.2), "failed", PI, 0.0)
        m.add(low_tail, "failed", PI, 0.0)
        m.add(_flat(0.9), "failed", 1.5, 0.0)
        m.add(_flat(1.1), "failed", 2.9, 0.0)  # a cause in the unknown stretch, above the weak claim
        m.refresh()
    unknown = ~np.isfinite(release.envelope)
    assert unknown.any() and np.array_equal(unknown, ~np.isfinite(hold.envelope))
    last = release.envelope[np.isfinite(release.envelope)][-1]
    np.testing.assert_allclose(hold.filled()[unknown], last)
    cut = math.floor((PI - max(0.05, release.delay.quantile(0.5))) / release.dtheta + 1e-9)
    weak = unknown & (np.arange(release.theta.size) < cut)
    assert weak.any() and (unknown & ~weak).any()
    np.testing.assert_allclose(release.filled()[weak], release.path(low_tail)[0][weak])
    # closer to pi than the delay's median, a late entry is likely: held at the last weak height
    np.testing.assert_allclose(release.filled()[unknown & ~weak], release.filled()[weak][-1])
    assert np.all(release.filled() <= hold.filled() + 1e-12)
    # no record's bound rises above a weak claim (with hold, halfway up to the held height does)
    assert np.all(release.lower_bounds() <= release.filled() + 1e-12)
    assert np.any(hold.lower_bounds()[unknown] > release.filled()[unknown] + 1e-3)
    assert hold.cause.keys() == release.cause.keys() and 3 in release.cause
    for j in hold.cause:
        assert all(np.array_equal(a, b) for a, b in zip(hold.cause[j], release.cause[j], strict=True))


def test_records_replay_to_the_same_state() -> None:
    rng = np.random.default_rng(2)
    m = _model()
    for _ in range(30):
        c = rng.uniform(0.3, 1.4, 6)
        o = WORLD.rollout(Policy(c), seed=int(rng.integers(99)))
        m.add(c, o.label, o.theta_fail, 0.0)
    r = _model()
    r.replay(m.records())
    m.refresh()
    r.refresh()
    assert np.array_equal(m.credible, r.credible) and np.array_equal(m.envelope, r.envelope)
    assert np.array_equal(m.delay.weights, r.delay.weights)


# -- the plan ------------------------------------------------------------------------------------------------
def test_batch_sizes_and_ladder() -> None:
    assert batch_sizes(9, 1) == [9] and batch_sizes(9, 3) == [3, 3, 3] and batch_sizes(9, 4) == [2, 2, 2, 3]
    assert batch_sizes(9, 20) == [1] * 9
    rungs = ladder(np.array([1.0, 0.2, 1.5, 1.0, 1.0, 1.0]), 3, 0.15)
    assert [r[0] for r in rungs] == pytest.approx([0.85, 0.7, 0.55]) and min(r.min() for r in rungs) == 0.0


def test_plan_exploits_a_credible_success_until_mu_succeed() -> None:
    p = FailureSettings()
    m = _model()
    x_ok, _ = minimax_fit(6)
    m.add(_flat(1.3), "failed", PI, 0.0)
    m.add(x_ok, "successful", None, -10.0)
    pool = np.random.default_rng(0).uniform(0.5, 1.5, (200, 6))
    taken = np.zeros(200, dtype=bool)
    gen = GenerationState(start=m.size, left=9, mu=4)
    inj, picks = plan_batch(m, p, gen, 9, pool, taken, np.zeros(6))
    assert sum(np.array_equal(i, x_ok) for i in inj) == 5 and len(inj) + len(picks) == 9
    assert taken.sum() == len(picks)
    # three rollouts left and none of them can make mu successes: no copies
    late = GenerationState(start=m.size, left=3, mu=4)
    inj, _ = plan_batch(m, p, late, 3, pool, np.zeros(200, dtype=bool), np.zeros(6))
    assert not any(np.array_equal(i, x_ok) for i in inj)
    first, _ = plan_batch(_model(), p, GenerationState(0, 9, 4), 9, pool, np.zeros(200, bool), _flat(1.2))
    assert len(first) == 7 and first[0] == pytest.approx(_flat(1.05))


# -- sessions -----------------------------------------------------------------------------------------------
def _session(seed: int, world=WORLD, **flat: object) -> LearningSession:
    spec = SurrogateSpec.of("failure-structure", **flat)
    return LearningSession.create(world, SessionConfig(seed=seed, surrogate=spec, stop_rule="success-region"))


def test_the_mean_lands_on_a_credible_success() -> None:
    """Whenever a generation starts with a credible success (and it is a real one: no label
    noise), its copies make mu successes and the mean after the generation is that success."""
    world = ToyWorld(replace(ToyGeometry.load(), sigma_delay=0.0))
    events = 0
    for seed in range(1, 7):
        s = _session(seed, world)
        while not s.finished:
            model = s.surrogate.model
            wins = [] if model is None else model.successes()
            target = None if not wins else model.x[wins[-1]].copy()
            s.run(max_generations=1)
            if target is not None:
                events += 1
                assert np.allclose(s.mean, target, atol=1e-9) and s.solved
        assert s.solved and s.result().rollouts <= 150
    assert events >= 1


@pytest.mark.parametrize("batches", [1, 3])
def test_resume_is_bit_exact(tmp_path: Path, batches: int) -> None:
    spec = SurrogateSpec.of("failure-structure", failure_batches=batches)
    cfg = SessionConfig(seed=12, surrogate=spec, max_rollouts=60, stop_rule="budget")
    world = ToyWorld()

    def trace(store: Store, sid: int) -> list[tuple]:
        return [(r.rollout_index, tuple(r.controls), r.outcome, r.f) for r in store.rollouts(sid)]

    with Store(tmp_path / f"ref{batches}.sqlite") as ref_store:
        ref = LearningSession.create(world, cfg, ref_store, world_name="toy")
        ref.run()
        reference = trace(ref_store, ref.id)
    with Store(tmp_path / f"cut{batches}.sqlite") as store:
        s = LearningSession.create(world, cfg, store, world_name="toy")
        sid = s.id
        rng = np.random.default_rng(batches)
        while not s.finished:
            for _ in range(int(rng.integers(1, 6))):
                cands = s.next_candidates()
                if not cands:
                    break
                c = cands[int(rng.integers(len(cands)))]
                s.report(c.rollout_id, world.rollout(c.policy, seed=c.seed))
            s = LearningSession.resume(store, sid, world=world)
        assert trace(store, sid) == reference


def test_batched_mirror_rolls_out_the_strategys_first_generation_and_plans() -> None:
    """Same normals: the first generation (the ladder and the pool picks) is the same in both
    engines; later, the batched engine's batches are what the plan makes of its own archive."""
    from tests.test_batched_strategies import batched_session, pycma_session

    spec = SurrogateSpec.of("failure-structure", failure_batches=3)
    ref, _ = pycma_session(spec, 4)
    got, _ = batched_session(spec, 4)
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-9)
    lam = SessionConfig().lam
    assert got[0].shape == (lam, 6) and all(g.shape == (3, 6) for g in got[1:])
    assert all(np.all((g >= 0) & (g <= PHI_MAX)) for g in got)


def test_sessions_solve_the_toy_in_both_engines() -> None:
    from knitcap.learn.batched import run_sessions
    from knitcap.worlds.toy_batched import BatchedToy

    seeds = list(range(8))
    cfg = SessionConfig(surrogate="failure-structure")
    res = run_sessions(cfg, seeds, BatchedToy(WORLD))
    assert np.mean(res <= 150) >= 0.75
    pycma = [_session(s).run() for s in seeds[:4]]
    assert sum(r.solved and r.rollouts <= 150 for r in pycma) >= 3
