"""ActiveCMA: private random stream, exact pickling, the box, and preselection's mean update."""

from __future__ import annotations

import math
import pickle
import warnings

import numpy as np
import pytest

from knitcap.learn.optimizer import ActiveCMA, default_popsize


def _f(x: np.ndarray) -> float:
    return float(np.sum((x - 0.3) ** 2))


def test_default_popsize_is_nine_for_six() -> None:
    assert default_popsize(6) == 9
    assert ActiveCMA(np.full(6, 1.2), seed=1).popsize == 9


def test_private_stream_and_reproducibility() -> None:
    np.random.seed(123)  # noqa: NPY002 - the global stream pycma must not touch
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    a = ActiveCMA(np.full(6, 1.2), seed=7)
    b = ActiveCMA(np.full(6, 1.2), seed=7)
    for _ in range(3):
        xa, xb = a.ask(), b.ask()
        assert all(np.array_equal(p, q) for p, q in zip(xa, xb, strict=True))
        a.tell(xa, [_f(x) for x in xa])
        b.tell(xb, [_f(x) for x in xb])
    assert np.array_equal(np.random.get_state()[1], before), "pycma touched the global stream"  # noqa: NPY002
    c = ActiveCMA(np.full(6, 1.2), seed=8)
    assert not np.array_equal(c.ask()[0], ActiveCMA(np.full(6, 1.2), seed=7).ask()[0])


def test_pickle_round_trip_asks_the_same() -> None:
    opt = ActiveCMA(np.full(6, 1.2), seed=3)
    for _ in range(4):
        xs = opt.ask()
        opt.tell(xs, [_f(x) for x in xs])
    copy = ActiveCMA.from_bytes(opt.to_bytes())
    for _ in range(3):
        xa, xb = opt.ask(60), copy.ask(60)
        assert all(np.array_equal(p, q) for p, q in zip(xa, xb, strict=True))
        opt.tell(xa[:9], [_f(x) for x in xa[:9]])
        copy.tell(xb[:9], [_f(x) for x in xb[:9]])
        assert np.array_equal(opt.es.mean, copy.es.mean)
        assert np.array_equal(opt.es.C, copy.es.C)
    # a copy's random state is its own: advancing the copy does not change what the original asks
    expected = ActiveCMA.from_bytes(opt.to_bytes()).ask()
    copy2 = pickle.loads(pickle.dumps(opt))
    copy2.ask()
    copy2.ask()
    assert all(np.array_equal(p, q) for p, q in zip(opt.ask(), expected, strict=True))


def test_candidates_and_mean_stay_in_the_box() -> None:
    opt = ActiveCMA(np.full(6, 1.5), sigma0=1.0, seed=5)
    for _ in range(5):
        xs = opt.ask(60)
        assert all(np.all((x >= 0) & (x <= math.pi / 2)) for x in xs)
        opt.tell(xs[:9], [-float(np.sum(x)) for x in xs[:9]])  # pushes against the upper bound
        m = opt.mean_in_box()
        assert np.all((m >= 0) & (m <= math.pi / 2))
        es = opt.es
        assert np.array_equal(m, es.gp.pheno(es.mean, into_bounds=es.boundary_handler.repair))


def _recombination_weights(lam: int) -> np.ndarray:
    """CMA-ES's default positive weights w_i ∝ ln((lam + 1) / 2) - ln i, i <= mu = lam // 2."""
    mu = lam // 2
    w = math.log((lam + 1) / 2) - np.log(np.arange(1, mu + 1))
    return w / w.sum()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_preselection_mean_update_matches_true_samples(seed: int) -> None:
    """Ask 60, tell 9 chosen ones: the new mean is m + sum w_i (x_i:9 - m) over the *told* samples
    sorted by their f (computed here from the samples, independently of pycma). The candidates stay
    far from the bounds, where BoundTransform is the identity."""
    x0 = np.full(6, math.pi / 4)
    opt = ActiveCMA(x0, sigma0=0.02, seed=seed)
    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        xs = opt.ask(60)
        chosen = [xs[i] for i in rng.choice(60, size=9, replace=False)]
        f = [float(rng.normal()) for _ in chosen]
        opt.tell(chosen, f)
    order = np.argsort(f)
    w = _recombination_weights(9)
    expected = x0 + sum(w[i] * (chosen[order[i]] - x0) for i in range(len(w)))
    assert np.allclose(opt.es.mean, expected, atol=1e-12)
    # telling copies with the same bytes is equivalent; a modified copy is not
    opt2 = ActiveCMA(x0, sigma0=0.02, seed=seed)
    xs2 = opt2.ask(60)
    assert all(np.array_equal(a, b) for a, b in zip(xs, xs2, strict=True))
    wrong = [c + 1e-3 for c in chosen]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opt2.tell(wrong, f)
    assert not np.allclose(opt2.es.mean, expected, atol=1e-6)
