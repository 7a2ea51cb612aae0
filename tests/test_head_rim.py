"""The sensor's rim (knitcap.head.rim): point incidences against a sphere's exact normals, the rim's
incidence against the cut a sensor makes on a sampled sphere, and the outline's gap with a rim
(knitcap.head.outline) against the ray's distance from a sphere's centre."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.outline import Outline
from knitcap.head.rim import (
    MIN_RIM_POINTS,
    RIM_FLOOR_DEG,
    point_incidence_deg,
    rim_incidence_deg,
    rim_sine,
    usable_rim_deg,
)
from knitcap.head.upper_spheroid import fibonacci_sphere

VIEWPOINT = np.array([0.0, -0.7, 0.7])


def _seen_sphere(radius: float, max_incidence_deg: float, n: int = 40000, noise: float = 0.0, seed: int = 0):
    """Points of a sphere at the origin that a camera at VIEWPOINT returns: the side facing it, up
    to ``max_incidence_deg`` of incidence (exact incidences alongside), with ``noise`` (m) of
    Gaussian noise along the ray."""
    p = radius * fibonacci_sphere(n)
    ray = p - VIEWPOINT
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    cos = -np.einsum("ij,ij->i", p / radius, ray)
    inc = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    keep = (cos > 0) & (inc <= max_incidence_deg)
    p, ray = p[keep], ray[keep]
    if noise:
        p = p + np.random.default_rng(seed).normal(0.0, noise, (len(p), 1)) * ray
    return p, inc[keep]


def test_point_incidence_is_the_sphere_normals_incidence():
    p, exact = _seen_sphere(0.1, 89.0)
    got = point_incidence_deg(p, p, VIEWPOINT)
    inner = exact < 85.0  # a rim point's neighbours lie on one side of it
    assert np.max(np.abs(got[inner] - exact[inner])) < 1.0


@pytest.mark.parametrize("cut", [70.0, 75.0, 80.0, 85.0])
def test_the_rim_incidence_is_the_sensors_cut(cut):
    p, _ = _seen_sphere(0.1, cut)
    got = rim_incidence_deg(p, VIEWPOINT, rng=np.random.default_rng(1))
    assert got is not None and abs(got - cut) < 2.0


def test_the_rim_incidence_orders_the_cuts_under_noise():
    got = [
        rim_incidence_deg(_seen_sphere(0.1, cut, noise=0.001)[0], VIEWPOINT, rng=np.random.default_rng(2))
        for cut in (70.0, 75.0, 80.0)
    ]
    assert got[0] < got[1] < got[2]


def test_too_few_points_say_nothing():
    p, _ = _seen_sphere(0.1, 80.0, n=2 * MIN_RIM_POINTS)
    assert rim_incidence_deg(p[: MIN_RIM_POINTS - 1], VIEWPOINT) is None
    assert rim_sine(None) == 1.0
    assert rim_sine(90.0) == 1.0
    assert rim_sine(30.0) == pytest.approx(0.5)
    assert rim_sine(120.0) == 1.0


@settings(max_examples=60, deadline=None)
@given(
    r=st.floats(0.05, 0.15),
    miss=st.floats(-0.04, 0.04),
    rim_deg=st.floats(60.0, 90.0),
    ux=st.floats(-1.0, 1.0),
    uy=st.floats(-1.0, -0.05),
    uz=st.floats(0.05, 1.0),
)
def test_with_a_rim_the_gap_is_the_ray_distance_minus_r_sin(r, miss, rim_deg, ux, uy, uz):
    """A ray passing ``r + miss`` from a sphere's centre (its nearest point in the upper back
    quarter): with the rim at theta, the gap is that distance minus r sin(theta), zero where the
    ray meets the sphere at incidence theta."""
    u = np.array([ux, uy, uz])
    if np.linalg.norm(u) < 0.1:
        return
    u /= np.linalg.norm(u)
    d = np.cross(u, [0.3, -0.5, 0.8])
    d /= np.linalg.norm(d)
    nearest = (r + miss) * u
    origin = nearest - 0.8 * d
    sphere = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [r, r, r])
    sin_rim = rim_sine(rim_deg)
    ray = Outline(origin, (nearest + 0.3 * d)[None], sin_rim=sin_rim)
    gap = ray.tangency(sphere.center[None], sphere.head2world[None], sphere.semi_axes[None])[0, 0]
    # the distance of the line from the centre, by sampling it
    t = np.linspace(-2.0, 2.0, 400001)
    dist = np.min(np.linalg.norm(origin + t[:, None] * d, axis=1))
    assert abs(gap - (dist - r * sin_rim)) < 1e-8


def test_a_measure_short_of_any_sensors_rim_is_raised_to_the_floor():
    """A cloud whose points stop at 55 degrees of incidence (a region of interest that cuts the
    head): the measure says so, and the outline uses the floor, not a quarter of the radius inward."""
    p, _ = _seen_sphere(0.1, 55.0)
    measured = rim_incidence_deg(p, VIEWPOINT, rng=np.random.default_rng(3))
    assert measured is not None and abs(measured - 55.0) < 2.0
    assert usable_rim_deg(measured) == RIM_FLOOR_DEG
    assert usable_rim_deg(80.0) == 80.0
    assert usable_rim_deg(95.0) == 90.0
    assert usable_rim_deg(None) is None and usable_rim_deg(float("nan")) is None
