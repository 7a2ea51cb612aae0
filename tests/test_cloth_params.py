"""Cloth world parameters and heads: bad input gets a clear one-line error (no simulation needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.head.model import HeadModel
from knitcap.worlds.cloth.heads import default_head, ellipse_perimeter, scaled_head
from knitcap.worlds.cloth.params import ClothParams
from knitcap.worlds.cloth.world import ClothWorld


def test_defaults_are_valid_and_round_trip() -> None:
    p = ClothParams()
    assert ClothParams.from_dict(p.to_dict()) == p
    q = p.with_changes(timestep=0.005, solver_iterations=30)
    assert ClothParams.from_dict(q.to_dict()) == q != p


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"cap_young": -3e4}, "cap_young must be > 0"),
        ({"friction": 0.0}, "friction must be > 0"),
        ({"cap_damping": -1.0}, "cap_damping must be >= 0"),
        ({"timestep": 0.05}, "too coarse"),
        ({"cap_around": 3}, "cap_around must be an integer >= 8"),
        ({"slip_force": float("nan")}, "finite"),
        ({"cap_poisson": 0.5}, "cap_poisson"),
        ({"stiffness": 1.0}, "unknown cloth parameter"),
    ],
)
def test_bad_parameters_raise(changes: dict, match: str) -> None:
    with pytest.raises(KnitcapError, match=match):
        ClothParams().with_changes(**changes)


def test_bad_parameters_through_create() -> None:
    with pytest.raises(KnitcapError, match="cap_young must be > 0"):
        ClothWorld.from_params(cap_young=-1.0)
    with pytest.raises(KnitcapError, match="head_friction must satisfy"):
        ClothWorld.from_params(variability={"head_friction": [1.0, 0.5]})
    with pytest.raises(KnitcapError, match="unknown variability parameter"):
        ClothWorld.from_params(variability={"wind": 1.0})


def test_cap_larger_than_the_head_is_refused() -> None:
    head = default_head()
    girth = ellipse_perimeter(head.ellipsoid.a, head.ellipsoid.b)
    too_big = girth / (2 * math.pi) * 1.02
    with pytest.raises(KnitcapError, match="not smaller than the head's girth"):
        ClothWorld.from_params(head=head, cap_rim_radius=too_big)
    # a cap that only just fits is accepted (no simulation is built until the first rollout), but not
    # when the variability can draw it 3 % larger
    ClothWorld.from_params(head=head, cap_rim_radius=girth / (2 * math.pi) * 0.95, variability="none")
    with pytest.raises(KnitcapError, match="not smaller than the head's girth"):
        ClothWorld.from_params(head=head, cap_rim_radius=girth / (2 * math.pi) * 0.985)


def test_upside_down_head_is_refused() -> None:
    e = default_head().ellipsoid
    flipped = HeadModel.from_semi_axes(*e.semi_axes)
    rot = np.diag([1.0, -1.0, -1.0])
    from knitcap.geometry.ellipsoid import Ellipsoid

    flipped = HeadModel(Ellipsoid.from_rotation(e.center, rot, e.semi_axes))
    with pytest.raises(KnitcapError, match="w axis must point up"):
        ClothWorld(flipped)


def test_scaled_head_scales_the_semi_axes_only() -> None:
    h = default_head()
    s = scaled_head(h, 1.1)
    np.testing.assert_allclose(s.ellipsoid.semi_axes, h.ellipsoid.semi_axes * 1.1)
    np.testing.assert_allclose(s.ellipsoid.center, h.ellipsoid.center)
    with pytest.raises(KnitcapError):
        scaled_head(h, -1.0)
