"""The clamped cubic B-spline, against an independent Cox-de Boor evaluation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.policy.spline import Policy, clamped_uniform_knots


def cox_de_boor(knots: np.ndarray, controls: np.ndarray, x: float, k: int = 3) -> float:
    """Textbook recursion (written independently of scipy)."""

    def basis(i: int, p: int, t: float) -> float:
        if p == 0:
            if knots[i] <= t < knots[i + 1] or (t == knots[-1] and knots[i] < t == knots[i + 1]):
                return 1.0
            return 0.0
        left = (
            0.0
            if knots[i + p] == knots[i]
            else (t - knots[i]) / (knots[i + p] - knots[i]) * basis(i, p - 1, t)
        )
        right = (
            0.0
            if knots[i + p + 1] == knots[i + 1]
            else (knots[i + p + 1] - t) / (knots[i + p + 1] - knots[i + 1]) * basis(i + 1, p - 1, t)
        )
        return left + right

    return sum(c * basis(i, k, x) for i, c in enumerate(controls))


controls = st.integers(4, 10).flatmap(lambda n: st.lists(st.floats(0, np.pi / 2), min_size=n, max_size=n))


def test_knots():
    np.testing.assert_allclose(
        clamped_uniform_knots(6), [0, 0, 0, 0, np.pi / 3, 2 * np.pi / 3, np.pi, np.pi, np.pi, np.pi]
    )
    np.testing.assert_allclose(clamped_uniform_knots(4), [0, 0, 0, 0, np.pi, np.pi, np.pi, np.pi])


@settings(max_examples=60, deadline=None)
@given(controls)
def test_against_cox_de_boor_ends_and_bounds(c):
    pol = Policy(c)
    x = np.linspace(0, np.pi, 23)
    ref = [cox_de_boor(pol.knots, np.array(c), xi) for xi in x]
    np.testing.assert_allclose(pol.phi(x), ref, atol=1e-12)
    assert pol.phi(0.0) == pytest.approx(c[0])
    assert pol.phi(np.pi) == pytest.approx(c[-1])
    dense = pol.phi(np.linspace(0, np.pi, 2001))
    assert dense.min() >= 0 and dense.max() <= np.pi / 2


@settings(max_examples=100, deadline=None)
@given(controls)
def test_at_most_n_minus_2_changes_of_direction(c):
    pol = Policy(c)
    slope = pol.dphi_dtheta(np.linspace(0, np.pi, 4001))
    s = np.sign(np.where(np.abs(slope) < 1e-9, 0, slope))
    s = s[s != 0]
    changes = int(np.sum(s[1:] != s[:-1]))
    assert changes <= len(c) - 2


def test_phi_mean_is_the_mean_over_even_theta():
    pol = Policy([0.2, 0.4, 0.6, 0.8, 1.0])
    x = np.linspace(0, np.pi, 1001)
    assert pol.phi_mean() == pytest.approx(
        np.mean([cox_de_boor(pol.knots, pol.controls, xi) for xi in x]), abs=1e-12
    )


@pytest.mark.parametrize(
    "c, message",
    [
        ([0.5, 0.5, 0.5], "N >= 4"),
        ([0.5, 0.5, np.nan, 0.5], "finite"),
        ([0.5, 0.5, 1.6, 0.5], "outside"),
        ([-0.1, 0.5, 0.5, 0.5], "outside"),
        (["a", 1, 1, 1], "numbers"),
    ],
)
def test_bad_controls(c, message):
    with pytest.raises(KnitcapError, match=message):
        Policy(c)
