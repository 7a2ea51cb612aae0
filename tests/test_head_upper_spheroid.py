"""The paper's spheroid of a triaxial head (knitcap.head.upper_spheroid), against independent
computations: a spheroid is its own answer, trimesh's surface area, and a free eight-parameter least
squares on trimesh's icosphere with the non-batched distance solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.geometry.distance import ellipsoid_signed_distance
from knitcap.geometry.ellipsoid import Ellipsoid, rotation_from_angles
from knitcap.head.upper_spheroid import surface_samples, upper_spheroid

angle = st.floats(-0.6, 0.6)


def _nose(e: Ellipsoid, height: float) -> np.ndarray:
    """A nose tip on the face side of ``e``, ``height`` (m) above its centre along w."""
    return e.center + e.head2world @ np.array([0.0, 1.05 * e.b, height])


@settings(max_examples=60, deadline=None)
@given(
    a=st.floats(0.06, 0.09),
    extra=st.floats(0.0, 0.03),
    cut=st.floats(-0.02, 0.05),
    al=angle,
    be=angle,
    ga=st.floats(-math.pi, math.pi),
)
def test_a_spheroid_is_its_own_upper_spheroid(a, extra, cut, al, be, ga):
    b = a + extra
    e = Ellipsoid.from_angles([0.1, -0.2, 0.9], al, be, ga, [a, b, b])
    got, rms = upper_spheroid(e, _nose(e, -0.01), cut=cut)
    assert np.allclose(got.semi_axes, e.semi_axes, atol=1e-6)
    assert np.allclose(got.center, e.center, atol=1e-6)
    assert abs(float(got.u @ e.u)) > 1 - 1e-9  # the symmetry plane is kept
    assert rms < 1e-6


@pytest.mark.parametrize("axes", [(0.075, 0.1, 0.09), (0.07, 0.088, 0.105), (0.08, 0.095, 0.095)])
def test_sample_areas_sum_to_trimesh_surface_area(axes):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=6)
    mesh.vertices = mesh.vertices * np.asarray(axes)
    _, area = surface_samples(axes, 4000)
    assert area.sum() == pytest.approx(mesh.area, rel=2e-3)


def _free_fit(e: Ellipsoid, nose: np.ndarray, cut: float) -> Ellipsoid:
    """The reference: trimesh's icosphere mapped onto ``e``, its faces above the cut weighted by
    their areas, and the oblate spheroid fitted with all eight parameters free (centre, three
    angles, a, b) by scipy's least squares on the bisection distance solver."""
    import trimesh
    from scipy.optimize import least_squares

    mesh = trimesh.creation.icosphere(subdivisions=5)
    mesh.vertices = mesh.vertices * e.semi_axes
    centroid, area = mesh.triangles_center, mesh.area_faces
    level = float(e.head2world[:, 2] @ (nose - e.center)) + cut
    keep = centroid[:, 2] >= level
    world = e.center + centroid[keep] @ e.head2world.T
    sw = np.sqrt(area[keep] / area[keep].mean())
    al, be, ga = e.angles
    x0 = np.concatenate([e.center, [al, be, ga, e.a, 0.5 * (e.b + e.c)]])

    def resid(x: np.ndarray) -> np.ndarray:
        local = (world - x[:3]) @ rotation_from_angles(x[3], x[4], x[5])
        return sw * ellipsoid_signed_distance(local, [abs(x[6]), abs(x[7]), abs(x[7])])[0]

    x = least_squares(resid, x0, x_scale=[0.01] * 3 + [0.05] * 3 + [0.01] * 2, xtol=1e-12).x
    return Ellipsoid.from_angles(x[:3], x[3], x[4], x[5], [abs(x[6]), abs(x[7]), abs(x[7])])


@pytest.mark.parametrize(
    "axes,cut",
    [
        ((0.075, 0.09, 0.105), 0.03),
        ((0.072, 0.104, 0.093), 0.03),
        ((0.08, 0.1, 0.09), 0.0),
        ((0.07, 0.09, 0.1), 0.05),
    ],
)
def test_agrees_with_a_free_least_squares_on_an_icosphere(axes, cut):
    e = Ellipsoid.from_angles([0.05, 0.3, 0.8], 0.2, -0.1, 0.7, list(axes))
    nose = _nose(e, -0.005)
    got, _ = upper_spheroid(e, nose, cut=cut)
    ref = _free_fit(e, nose, cut)
    # agreement to 0.06 mm (the icosphere's faces at the cut); with the samples unweighted by their
    # areas the centre is 0.07-0.2 mm off on three of the four
    assert np.allclose(got.semi_axes, ref.semi_axes, atol=8e-5)
    assert np.linalg.norm(got.center - ref.center) < 6e-5
    assert abs(float(got.u @ ref.u)) > math.cos(math.radians(1.0))  # w is free about u when b = c


def test_no_nearby_spheroid_fits_the_upper_surface_better():
    e = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.074, 0.092, 0.106])
    nose = _nose(e, -0.01)
    got, _ = upper_spheroid(e, nose)
    pts, area = surface_samples(e.semi_axes, 20000)
    keep = pts[:, 2] >= float(nose[2]) + 0.03
    pts, area = pts[keep], area[keep]

    def wms(s: Ellipsoid) -> float:
        d = s.signed_distance(pts)
        return float(np.sum(area * d * d) / np.sum(area))

    best = wms(got)
    rng = np.random.default_rng(7)
    for _ in range(40):
        dc = rng.normal(0.0, 0.0015, 3)
        da = rng.normal(0.0, 0.0015, 2)
        near = Ellipsoid.from_rotation(
            got.center + dc, got.head2world, [got.a + da[0], got.b + da[1], got.b + da[1]]
        )
        assert wms(near) >= best * (1 - 1e-3)


def test_a_cut_above_the_head_is_refused():
    e = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.1, 0.1])
    with pytest.raises(KnitcapError, match="no upper head"):
        upper_spheroid(e, _nose(e, 0.0), cut=0.2)
    with pytest.raises(KnitcapError, match="cut"):
        upper_spheroid(e, _nose(e, 0.0), cut=float("nan"))


@pytest.mark.parametrize("length,height", [(0.090, 0.106), (0.104, 0.092)])
def test_a_tall_and_a_long_head_are_fitted_near_their_best_spheroid(length, height):
    """A procedural head taller than long (and one longer than tall), three placements through the
    Kinect v1 model: the spheroid taken from the triaxial refinement stays within 1.2 times the head's
    best spheroid's RMSD over the true upper head on every placement; on the tall head, whose length a
    spheroid refined directly overestimates (ratio 1.27-1.40 here), it gains at least 0.15 on average.
    With the fit's own generations: at 40, CMA-ES had not settled on the long head's first placement,
    whose ratio then moved 1.17 -> 1.26 with a tilt 0.5 degrees different (1.05 -> 1.03 at 60)."""
    from knitcap.studies.head_fit.population import Placement
    from knitcap.studies.head_fit.subjects import MannequinSpec, build_subject
    from knitcap.studies.head_fit.trials import run_population_trial

    spec = MannequinSpec(
        "tall" if height > length else "long", 0.076, length, height, 0.02, 1.0, 0.0, 0.01, 0.006
    )
    subject = build_subject(spec, None, seed=3)
    ratios: dict[bool, list[float]] = {True: [], False: []}
    for i, (yaw, x) in enumerate([(-12.0, -0.04), (3.0, 0.0), (15.0, 0.05)]):
        pl = Placement(i, yaw, x, 0.02, 100 + i, False)
        for tri in (True, False):
            rec = run_population_trial(subject, pl, "kinect1", fit_options={"triaxial": tri})
            assert not rec["refused"], rec["reason"]
            ratios[tri].append(rec["ratio"])
            assert math.isnan(rec["triaxial_b_mm"]) != tri
    assert max(ratios[True]) < 1.2
    if height > length:
        assert np.mean(ratios[True]) < np.mean(ratios[False]) - 0.15


def test_a_head_whose_top_is_near_the_nose_falls_back_to_its_upper_half():
    from knitcap.head.upper_spheroid import UPPER_CUT, head_spheroid

    e = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.1, 0.09])
    got, cut = head_spheroid(e, _nose(e, -0.01))
    assert cut == UPPER_CUT
    assert np.allclose(got.semi_axes, upper_spheroid(e, _nose(e, -0.01))[0].semi_axes)
    high = _nose(e, 0.075)  # 3 cm above it is past the top (9 cm)
    got, cut = head_spheroid(e, high)
    assert cut == pytest.approx(-0.075)
    assert np.allclose(got.semi_axes, upper_spheroid(e, high, cut=-0.075)[0].semi_axes)
    assert got.c == got.b
