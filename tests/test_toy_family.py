"""The toy family (issue 16): seeded members, each feasible for N = 6, the regions, the ceiling,
the label noise, the registry and the world protocols."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.stats import binomtest, kstest

from knitcap import seeds
from knitcap.errors import KnitcapError
from knitcap.outcome import Outcome
from knitcap.policy.spline import Policy
from knitcap.policy.spline import grid_design_matrix as _basis
from knitcap.worlds import make_world
from knitcap.worlds.base import BatchWorld, Describable, SuccessOracle, World
from knitcap.worlds.noisy import NoisyWorld, corrupt
from knitcap.worlds.toy import ToyGeometry, ToyWorld, minimax_fit
from knitcap.worlds.toy_family import (
    CENTRE_RANGE,
    DELAY_RANGE,
    HALF_WIDTH_RANGE,
    MIN_SLACK,
    NOISE_RANGE,
    FamilyGeometry,
    Shape,
    ToyFamilyWorld,
    band_slack,
    draw_geometry,
)

MEMBERS = [draw_geometry("tuning", w) for w in range(40)]


def test_members_are_seeded_feasible_and_in_range() -> None:
    for m in MEMBERS:
        g = m.geometry
        c = g.center(g.theta)
        assert CENTRE_RANGE[0] - 1e-12 <= c.min() and c.max() <= CENTRE_RANGE[1] + 1e-12
        assert HALF_WIDTH_RANGE[0] <= g.half_width <= HALF_WIDTH_RANGE[1]
        assert DELAY_RANGE[0] <= g.sigma_delay <= DELAY_RANGE[1]
        assert NOISE_RANGE[0] <= m.label_noise <= NOISE_RANGE[1]
        assert 1 <= len(g.shapes) <= 4 and m.slack >= MIN_SLACK
        # the deepest 6-point path succeeds in the (noise-free) world, and so does every path
        # within the slack of it (sup norm on the controls)
        x, t = band_slack(6, g)
        toy = ToyWorld(g)
        assert toy.in_success_region(x)
        rng = np.random.default_rng(m.world)
        for _ in range(5):
            y = np.clip(x + rng.uniform(-0.99 * t, 0.99 * t, 6), 0, math.pi / 2)
            assert toy.rollout(Policy(y), seed=1).label == "successful"
    assert draw_geometry("tuning", 3) == MEMBERS[3]
    held = [draw_geometry("held-out", w).geometry for w in range(10)]
    assert all(h != m.geometry for h, m in zip(held, MEMBERS, strict=False))
    assert 0.05 < np.mean([m.geometry.ceiling is not None for m in MEMBERS]) < 0.6
    assert len({round(m.geometry.sigma_delay, 6) for m in MEMBERS}) == len(MEMBERS)


def test_band_slack_against_minimax_fit_and_brute_force() -> None:
    for m in MEMBERS[:12]:
        g = replace(m.geometry, ceiling=None)
        x, t = band_slack(6, g)
        _, dev = minimax_fit(6, g)  # the toy's Chebyshev fit of the centre line
        assert t == pytest.approx(g.half_width - dev, abs=1e-7)
    g = MEMBERS[0].geometry
    x, t = band_slack(6, g)
    phi = Policy(x).phi(g.theta)
    assert np.all(phi >= g.lower(g.theta) + t - 1e-9) and np.all(phi <= g.upper(g.theta) - t + 1e-9)
    # no path keeps t + 1e-4: the feasibility problem is infeasible (an independent programme)
    b = _basis(6, g.theta.size)
    lo, hi = g.lower(g.theta) + t + 1e-4, g.upper(g.theta) - t - 1e-4
    res = linprog(np.zeros(6), A_ub=np.vstack([-b, b]), b_ub=np.r_[-lo, hi], bounds=[(0, math.pi / 2)] * 6)
    assert res.status == 2
    # the project's toy: its default numbers are unchanged
    _, dev = minimax_fit(6)
    assert round(dev, 4) == 0.0340
    assert band_slack(6, ToyGeometry.load())[1] == pytest.approx(0.115 - dev, abs=1e-7)


@settings(max_examples=25, deadline=None)
@given(
    amp=st.floats(-0.3, 0.3),
    mu=st.floats(0.0, math.pi),
    width=st.floats(0.15, 0.6),
    h=st.floats(0.08, 0.16),
)
def test_band_slack_is_the_largest_margin(amp: float, mu: float, width: float, h: float) -> None:
    g = FamilyGeometry(0.8, (Shape("bump", amp, mu, width),), h, 0.0)
    x, t = band_slack(6, g)
    phi = Policy(x).phi(g.theta)
    margin = min(np.min(phi - g.lower(g.theta)), np.min(g.upper(g.theta) - phi))
    assert margin == pytest.approx(t, abs=1e-7)
    rng = np.random.default_rng(0)  # no random path near it does better
    ys = np.clip(x + rng.normal(0, 0.05, (500, 6)), 0, math.pi / 2)
    p = ys @ _basis(6, g.theta.size).T
    depth = np.minimum(np.min(p - g.lower(g.theta), axis=1), np.min(g.upper(g.theta) - p, axis=1))
    assert np.all(depth <= t + 1e-9)


def test_regions_and_the_ceiling() -> None:
    m = next(m for m in MEMBERS if m.geometry.ceiling is not None)
    g = m.geometry
    world = ToyFamilyWorld.from_params(family="tuning", world=m.world, label_noise=0.0)
    c = g.ceiling
    assert c is not None
    # a path at phi_c + h (on the nominal upper edge) fails at the release under the ceiling
    x, _ = band_slack(6, g)
    i = int(np.argmin(np.abs(g.theta - c.centre)))
    top = x + (g.center(g.theta)[i] + g.half_width - 0.25 * c.amplitude - Policy(x).phi(g.theta)[i])
    o = world.rollout(Policy(np.clip(top, 0, math.pi / 2)), seed=3)
    assert o.label == "failed" and o.theta_fail == math.pi and o.details["region"] == "above"
    without = ToyFamilyWorld.from_params(family="tuning", world=m.world, label_noise=0.0, second_mode=False)
    assert without.geometry.ceiling is None and without.member.slack >= m.slack - 1e-9
    added = ToyFamilyWorld.from_params(family="tuning", world=m.world, second_mode=True)
    assert added.geometry.ceiling == c
    low = world.rollout(Policy(np.clip(x - 0.5, 0, math.pi / 2)), seed=5)
    assert low.label == "failed" and low.theta_fail < math.pi and low.details["region"] == "below"


def test_registry_protocols_and_describe() -> None:
    w = make_world("toy-family", family="held-out", world=17)
    assert isinstance(w, ToyFamilyWorld)
    for proto in (World, BatchWorld, SuccessOracle, Describable):
        assert isinstance(w, proto)
    d = json.loads(json.dumps(w.describe()))
    assert FamilyGeometry.from_dict(d["geometry"]) == w.geometry
    assert d["family"] == "held-out" and d["member"] == 17
    v = make_world("toy-family", family="held-out", world=17, sigma_delay=math.pi / 4, label_noise=0.1)
    assert v.geometry.sigma_delay == math.pi / 4 and v.label_noise == 0.1
    assert v.geometry.shapes == w.geometry.shapes
    for bad, msg in (
        ({"family": "train"}, "family must be one of tuning, held-out"),
        ({"world": -1}, "world must be an integer"),
        ({"label_noise": 1.5}, "label_noise must lie in"),
        ({"sigma_delay": math.nan}, "sigma_delay must be a finite number"),
        ({"second_mode": "yes"}, "second_mode must be true or false"),
        ({"bogus": 1}, "does not take bogus"),
    ):
        with pytest.raises(KnitcapError, match=msg):
            make_world("toy-family", **bad)
    with pytest.raises(KnitcapError, match="schema"):
        FamilyGeometry.from_dict({"base": 1})


def test_batch_equals_loop_and_seeds_matter() -> None:
    w = make_world("toy-family", family="tuning", world=5, label_noise=0.3)
    rng = np.random.default_rng(2)
    policies = [Policy(c) for c in rng.uniform(0.2, 1.4, (60, 6))]
    sds = list(range(100, 160))
    assert w.rollout_batch(policies, sds) == [
        w.rollout(p, seed=s) for p, s in zip(policies, sds, strict=True)
    ]
    assert w.rollout_batch(policies, sds) == w.rollout_batch(policies, sds)


def test_flip_noise_rates_and_angles() -> None:
    g = MEMBERS[1].geometry
    x, _ = band_slack(6, g)
    noisy = ToyFamilyWorld.from_params(family="tuning", world=1, label_noise=0.1)
    n = 2000
    outs = noisy.rollout_batch([Policy(x)] * n, list(range(n)))
    lies = [o for o in outs if o.label == "failed"]
    assert binomtest(len(lies), n, 0.1).pvalue > 1e-3  # successes reported as failures at rate p
    assert all(o.details["noise"] and o.details["true_label"] == "successful" for o in lies)
    assert kstest([o.theta_fail / math.pi for o in lies], "uniform").pvalue > 1e-3
    high = noisy.rollout_batch([Policy(np.full(6, 1.55))] * n, list(range(n)))  # fails at the release
    wins = [o for o in high if o.label == "successful"]
    assert binomtest(len(wins), n, 0.1).pvalue > 1e-3 and all(
        o.details["true_label"] == "failed" for o in wins
    )
    assert not noisy.in_success_region(np.full(6, 1.55))  # the oracle is the truth


def test_noise_stream_is_the_named_one_and_false_failure_mode() -> None:
    base = Outcome("successful", 0.8, details={"region": "tube"})
    for seed in range(300):
        rng = seeds.generator(seed, seeds.LABEL_NOISE)
        lie = rng.random() < 0.2
        t = rng.uniform(0, math.pi)
        o = corrupt(base, seed, 0.2, "false-failure")
        assert (o.label == "failed") == lie
        if lie:
            assert o.theta_fail == t and o.phi_mean == 0.8
        failed = Outcome("failed", 0.8, theta_fail=1.0)
        f = corrupt(failed, seed, 0.2, "false-failure")
        assert f.label == "failed" and f.theta_fail == (t if lie else 1.0)
    toy = ToyWorld()
    nw = NoisyWorld(toy, 0.5, mode="false-failure")
    assert nw.in_success_region(minimax_fit(6)[0]) and "label_noise" in nw.describe()
    with pytest.raises(KnitcapError, match="mode must be one of"):
        NoisyWorld(toy, 0.1, mode="sometimes")
    with pytest.raises(KnitcapError, match="label noise must lie in"):
        NoisyWorld(toy, -0.1)


def test_toy_world_takes_any_tube_geometry() -> None:
    g = MEMBERS[2].geometry
    a, b = ToyWorld(g), ToyFamilyWorld.from_params(family="tuning", world=2, label_noise=0.0)
    pol = [Policy(c) for c in np.random.default_rng(4).uniform(0.2, 1.4, (30, 6))]
    assert a.rollout_batch(pol, list(range(30))) == b.rollout_batch(pol, list(range(30)))
    with pytest.raises(KnitcapError, match="needs theta, lower"):
        ToyWorld(object())  # type: ignore[arg-type]

    class Uneven:
        sigma_delay = 0.1
        theta = np.r_[0.0, 0.1, math.pi]

        def lower(self, t):
            return np.zeros_like(t)

        def upper(self, t):
            return np.ones_like(t)

    with pytest.raises(KnitcapError, match="evenly spaced"):
        ToyWorld(Uneven())  # type: ignore[arg-type]
