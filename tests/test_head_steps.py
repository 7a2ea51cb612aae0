"""Each step of the head pipeline (paper §III) against a brute-force or independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.heuristics import initial_ellipsoid
from knitcap.head.refine import candidate_ellipsoids, refine_ellipsoid
from knitcap.head.segment import connected_regions, find_table_height, segment_head
from knitcap.head.symmetry import _masked_ncc, range_image, symmetry_measure
from knitcap.head.tilt import cylinder_mse, fit_tilt, grid_argmin, tilt_frame

RNG = np.random.default_rng(1)


# ------------------------------------------------------------------ (a) segmentation
def test_connected_regions_match_a_brute_force_graph():
    pts = RNG.uniform(0, 0.1, size=(300, 3))
    labels = connected_regions(pts, voxel=0.01)
    vox = np.floor((pts - pts.min(axis=0)) / 0.01).astype(int)
    cheb = np.max(np.abs(vox[:, None, :] - vox[None, :, :]), axis=2)
    i, j = np.nonzero(cheb <= 1)
    n, ref = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(300, 300)), directed=False)
    assert labels.max() + 1 == n
    for lab in range(n):  # the same partition
        assert len(set(ref[labels == lab])) == 1
    sizes = np.bincount(labels)
    assert np.all(np.diff(sizes) <= 0)  # label 0 is the biggest


def test_segment_finds_the_head_above_the_table_and_ignores_clutter():
    table = np.column_stack([RNG.uniform(-0.5, 0.5, 40000), RNG.uniform(-0.5, 0.5, 40000), np.zeros(40000)])
    d = RNG.normal(size=(6000, 3))
    head = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.09 + [0.0, 0.0, 0.35]
    neck = np.column_stack(
        [RNG.normal(0, 0.02, 2000), RNG.normal(0, 0.02, 2000), RNG.uniform(0.0, 0.27, 2000)]
    )
    clutter = RNG.normal(0, 0.02, size=(500, 3)) + np.array([0.35, 0.3, 0.1])
    pts = np.vstack([table, head, neck, clutter])
    assert find_table_height(pts) == pytest.approx(0.0, abs=0.003)
    seg = segment_head(pts, viewpoint=[0.0, 0.8, 0.8])
    got = set(seg.head_index.tolist())
    head_ids = set(range(40000, 46000))
    assert head_ids <= got
    assert not got & set(range(48000, 48500))  # no clutter
    assert all(pts[i, 2] >= 0.44 - 0.28 - 1e-9 for i in got)


def test_segment_keeps_a_head_cut_off_from_bigger_shoulders():
    """A band of lost data under the chin (the stereo shadow) separates the head from the
    shoulders, which are the bigger region: the head stacked on them is kept, clutter beside it
    (as big as the head, but not over the shoulders) is not."""
    rng = np.random.default_rng(14)
    table = np.column_stack([rng.uniform(-0.6, 0.6, 40000), rng.uniform(-0.6, 0.6, 40000), np.zeros(40000)])
    shoulders = np.column_stack(
        [rng.uniform(-0.22, 0.22, 9000), rng.uniform(-0.08, 0.08, 9000), rng.uniform(0.05, 0.15, 9000)]
    )
    d = rng.normal(size=(4000, 3))
    head = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.09 + [0.0, 0.0, 0.30]
    head = head[head[:, 2] > 0.18]  # nothing between 0.15 and 0.18: two regions
    d = rng.normal(size=(len(head), 3))
    clutter = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.06 + [0.5, 0.45, 0.3]
    pts = np.vstack([table, shoulders, head, clutter])
    seg = segment_head(pts, viewpoint=[0.0, 0.9, 0.8])
    got = set(seg.head_index.tolist())
    n0 = 40000 + 9000
    assert set(range(n0, n0 + len(head))) <= got  # the head, all of it
    assert not got & set(range(n0 + len(head), len(pts)))  # no clutter
    top = pts[n0 : n0 + len(head), 2].max()
    assert all(pts[i, 2] >= top - 0.28 - 1e-9 for i in got)


def test_segment_errors():
    with pytest.raises(KnitcapError, match="no head in the region of interest"):
        segment_head(RNG.normal(size=(1000, 3)), roi=(5, 6, 5, 6, 5, 6))
    with pytest.raises(KnitcapError, match="millimetres"):
        segment_head(RNG.uniform(0, 100, size=(3000, 3)) + np.array([0, 0, 1000.0]), viewpoint=[0, 0, 1000.0],
                     max_range=1e6)  # fmt: skip


# ------------------------------------------------------------------ (b) symmetry and nose
def test_range_image_is_a_z_buffer():
    pts = RNG.uniform(-0.05, 0.05, size=(400, 3))
    phi = 0.3
    img = range_image(pts, phi, cell=0.01, half_width=0.06)
    m = pts.mean(axis=0)
    d = np.array([math.cos(phi), math.sin(phi), 0])
    e = np.array([-math.sin(phi), math.cos(phi), 0])
    brute = {}
    for k, p in enumerate(pts):
        col = int(np.floor(((p - m) @ e + 0.06) / 0.01))
        row = int(np.floor((img.z_top - p[2]) / 0.01))
        r = (p - m) @ d
        if (row, col) not in brute or r > brute[(row, col)][0]:
            brute[(row, col)] = (r, k)
    assert np.isfinite(img.depth).sum() == len(brute)
    for (row, col), (r, k) in brute.items():
        assert img.depth[row, col] == pytest.approx(r)
        assert img.index[row, col] == k


def test_symmetry_measure_brute_force_and_minimum_at_the_axis():
    cols = np.arange(40)
    img = np.tile(-0.001 * (cols - 17.5) ** 2, (30, 1)) + RNG.normal(0, 1e-4, (30, 40))
    img[:5, :8] = np.nan
    axes = np.arange(20, 52)
    got = symmetry_measure(img, axes, max_offset=10, clip=0.01, min_overlap=0.0)
    q = 35  # the axis at column 17.5
    diffs = []
    for k in range(1, 11):
        right = q // 2 + k
        left = q - right
        if left < 0 or right >= 40:
            continue
        for r in range(30):
            a, b = img[r, left], img[r, right]
            if np.isfinite(a) and np.isfinite(b):
                diffs.append(min(abs(a - b), 0.01) ** 2)
    assert got[axes == q][0] == pytest.approx(np.mean(diffs) / 0.01**2)
    assert axes[np.argmin(got)] == q


@settings(max_examples=10, deadline=None)
@given(
    yaw=st.floats(-20.0, 20.0),
    tx=st.floats(-0.05, 0.05),
    ty=st.floats(-0.05, 0.05),
    off=st.sampled_from([-0.003, -0.0015, 0.0, 0.0015, 0.003]),
)
def test_the_mirror_axis_lies_on_the_plane_of_symmetry(yaw, tx, ty, off):
    """A cloud mirror-symmetric about a known vertical plane (a face-like cap with a nose, facing
    the camera turned by ``yaw``, the plane ``off`` to the side of the centroid by an extra,
    unmirrored blob at the back; a multiple of the search's half-cell step, so that the plane is
    one of the axes searched): the axis found (its s_axis, from which every nose tip and symmetry
    plane is built) lies on that plane within 0.5 mm. Until the half-cell fix every axis lay
    1.5 mm to the side of the one the symmetry measure had found."""
    from knitcap.head.symmetry import symmetry_candidates

    rng = np.random.default_rng(7)
    n = 15000
    u, w = rng.uniform(-1.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    x, z = 0.07 * u, 0.1 * w
    y = 0.09 * np.sqrt(np.clip(1 - u**2 - 1.2 * (w - 0.5) ** 2, 0, None))
    y += 0.02 * np.exp(-((x / 0.01) ** 2) - ((z - 0.05) / 0.02) ** 2)
    half = np.stack([x, y, z], axis=1)
    pts = np.concatenate([half, half * [-1.0, 1.0, 1.0]])  # symmetric about x = 0
    # a blob far behind the face (out of the range images' depth order, never in front) moves the
    # centroid off the plane by `off`
    k = 4000
    blob = np.stack([np.full(k, 0.0), np.full(k, -0.12), rng.uniform(0.0, 0.1, k)], axis=1)
    blob[:, 0] = off * (len(pts) + k) / k
    pts = np.concatenate([pts, blob])
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = pts @ rot.T + [tx, ty, 0.0]
    normal = rot @ np.array([1.0, 0.0, 0.0])
    plane_point = np.array([tx, ty, 0.0])
    toward = plane_point + rot @ np.array([0.0, 1.0, 0.05])
    cands = symmetry_candidates(world, toward, search_deg=10.0)
    best = min(cands, key=lambda a: a.measure)
    axis_point = best.image.center + best.s_axis * best.e
    assert abs((axis_point - plane_point) @ normal) <= 0.0005
    assert abs(math.degrees(math.atan2(best.d @ normal, best.d @ (rot @ [0.0, 1.0, 0.0])))) <= 3.0


def test_masked_ncc_equals_pearson_on_full_windows():
    t = RNG.normal(size=(5, 4))
    w = RNG.normal(size=(3, 5, 4))
    w[1] = 2.0 * t + 0.3
    got = _masked_ncc(w, t)
    for k in range(3):
        assert got[k] == pytest.approx(np.corrcoef(w[k].ravel(), t.ravel())[0, 1])
    assert got[1] == pytest.approx(1.0)


# ------------------------------------------------------------------ (c) tilt
def test_cylinder_mse_against_point_line_distances():
    local = RNG.normal(0, 0.03, size=(50, 3))
    alpha, shift, radius = 0.2, 0.07, 0.08
    got = cylinder_mse(local, [alpha], [shift], radius)[0, 0]
    v_a = np.array([0.0, math.cos(alpha), math.sin(alpha)])
    axis_dir = np.array([0.0, -math.sin(alpha), math.cos(alpha)])
    point_on_axis = -shift * v_a
    dist = np.linalg.norm(np.cross(local - point_on_axis, axis_dir), axis=1)
    assert got == pytest.approx(np.mean((dist - radius) ** 2))


@pytest.mark.parametrize("alpha_deg", [-12.0, 0.0, 7.5])
def test_fit_tilt_recovers_the_axis_of_a_cylinder(alpha_deg):
    alpha = math.radians(alpha_deg)
    rot = tilt_frame([math.cos(0.4), math.sin(0.4), 0.0], alpha)  # u, v, w of a head turned by 0.4 rad
    u, v, w = rot.T
    ang = RNG.uniform(-0.8, 0.8, 3000)
    h = RNG.uniform(-0.06, 0.06, 3000)
    nose = np.array([0.1, 0.2, 0.3])
    centre = nose - 0.08 * v
    pts = centre + 0.08 * (np.sin(ang)[:, None] * u + np.cos(ang)[:, None] * v) + h[:, None] * w
    pts += RNG.normal(0, 0.0005, pts.shape)
    res = fit_tilt(pts, nose, u)
    assert math.degrees(res.alpha) == pytest.approx(alpha_deg, abs=0.51)
    assert res.shift == pytest.approx(0.08, abs=0.0015)


def _cylinder_face(alpha: float, rng: np.random.Generator, n: int = 3000):
    """Points of a face-like cylinder (radius 8 cm, axis tilted by ``alpha``) in front of which a
    nose tip stands 25 mm: the points, the tip, and the symmetry plane's normal u."""
    u, v, w = tilt_frame([math.cos(0.4), math.sin(0.4), 0.0], alpha).T
    base = np.array([0.1, 0.2, 0.3])  # where the nose meets the face
    ang, h = rng.uniform(-0.8, 0.8, n), rng.uniform(-0.06, 0.06, n)
    pts = base - 0.08 * v + 0.08 * (np.sin(ang)[:, None] * u + np.cos(ang)[:, None] * v) + h[:, None] * w
    return pts + rng.normal(0, 0.0005, pts.shape), base + 0.025 * v, u


@settings(max_examples=25, deadline=None)
@given(
    alpha_deg=st.floats(-15.0, 15.0),
    seed=st.integers(0, 2**16),
    n_nose=st.integers(1, 400),
)
def test_fit_tilt_leaves_out_the_nose_whatever_it_is(alpha_deg, seed, n_nose):
    """Any points within NOSE_EXCLUSION of the tip and NOSE_HALF_WIDTH of the symmetry plane (a
    nose of any shape, its shadow's edge, noise) leave the tilt's fit as it was without them, bit
    for bit; they are counted as excluded (against a brute-force count); the paper's fit
    (``nose_exclusion=0``) keeps them."""
    from knitcap.head.tilt import NOSE_EXCLUSION, NOSE_HALF_WIDTH

    rng = np.random.default_rng(seed)
    face, tip, u = _cylinder_face(math.radians(alpha_deg), rng, n=1200)
    rel = face - tip
    face = face[~((np.abs(rel @ u) < NOSE_HALF_WIDTH) & (np.linalg.norm(rel, axis=1) < NOSE_EXCLUSION))]
    # junk in the nose's zone: uniform in the ball of the exclusion's radius, clipped to the slab
    d = rng.normal(size=(n_nose, 3))
    radii = NOSE_EXCLUSION * 0.999 * rng.uniform(size=(n_nose, 1)) ** (1 / 3)
    d *= radii / np.linalg.norm(d, axis=1)[:, None]
    across = d @ u
    d -= np.outer(across * (1.0 - 0.999 * NOSE_HALF_WIDTH / np.maximum(np.abs(across), NOSE_HALF_WIDTH)), u)
    junk = tip + d
    assert np.all(np.abs((junk - tip) @ u) < NOSE_HALF_WIDTH)
    assert np.all(np.linalg.norm(junk - tip, axis=1) < NOSE_EXCLUSION)
    without = fit_tilt(face, tip, u, max_points=10**6)
    with_nose = fit_tilt(np.vstack([face, junk]), tip, u, max_points=10**6)
    assert (with_nose.alpha, with_nose.shift, with_nose.mse) == (without.alpha, without.shift, without.mse)
    assert with_nose.n_nose_excluded == n_nose and without.n_nose_excluded == 0
    kept = fit_tilt(np.vstack([face, junk]), tip, u, max_points=10**6, nose_exclusion=0.0)
    assert kept.n_nose_excluded == 0 and kept.n_points == with_nose.n_points


def test_fit_tilt_rejects_an_impossible_nose_exclusion():
    face, tip, u = _cylinder_face(0.0, np.random.default_rng(0))
    for bad in (-0.01, math.nan, 0.07, 0.1):
        with pytest.raises(KnitcapError, match="nose left out of the tilt fit"):
            fit_tilt(face, tip, u, nose_exclusion=bad)


# ------------------------------------------------------------------ (d) heuristics, eq. (1)
def test_initial_ellipsoid_follows_eq1():
    rot = tilt_frame([1.0, 0.0, 0.0], 0.0)
    nose = np.array([0.0, 0.1, -0.03])
    pts = RNG.uniform([-0.08, -0.1, -0.1], [0.08, 0.1, 0.12], size=(5000, 3))
    init = initial_ellipsoid(
        pts, nose, rot, vertical_percentile=90, width_percentile=80, width_above_nose=False
    )  # the paper's heuristic: the half-width from every head point
    heights = pts[:, 2] - nose[2]
    d_vert = np.percentile(heights[heights > 0], 90)
    a = np.percentile(np.abs(pts[:, 0] - nose[0]), 80)
    e = init.ellipsoid
    assert e.b == pytest.approx(0.75 * d_vert) and e.c == pytest.approx(0.75 * d_vert)
    assert e.a == pytest.approx(a)
    assert np.allclose(e.center, nose - e.b * np.array([0, 1, 0]) + e.c / 3 * np.array([0, 0, 1]))


def test_the_initial_half_width_is_the_head_s_not_the_shoulders():
    """A head (the upper half of a spheroid, a = 75 mm, above a neck) on shoulders 36 cm wide,
    13 cm below the nose: by default the half-width comes from the points above the nose tip
    (checked against their percentile, taken here) and is the head's; the paper's heuristic over
    every head point gives the shoulders'."""
    rng = np.random.default_rng(4)
    rot = tilt_frame([1.0, 0.0, 0.0], 0.0)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    skull = d[d[:, 2] > -0.3] * [0.075, 0.1, 0.1]  # centred at the origin, the nose 3 cm below it
    nose = np.array([0.0, 0.1, -0.03])
    neck = np.column_stack(
        [rng.uniform(-0.05, 0.05, 800), rng.uniform(-0.04, 0.04, 800), rng.uniform(-0.14, -0.05, 800)]
    )
    shoulders = np.column_stack(
        [rng.uniform(-0.18, 0.18, 1500), rng.uniform(-0.12, 0.02, 1500), rng.uniform(-0.19, -0.16, 1500)]
    )
    pts = np.vstack([skull, neck, shoulders])
    got = initial_ellipsoid(pts, nose, rot)
    above = pts[pts[:, 2] > nose[2]]
    assert got.half_width == pytest.approx(np.percentile(np.abs(above[:, 0] - nose[0]), 95))
    assert 0.06 < got.ellipsoid.a < 0.076
    paper = initial_ellipsoid(pts, nose, rot, width_above_nose=False)
    assert paper.ellipsoid.a > 0.13  # the shoulders' width
    assert paper.d_vert == got.d_vert  # the height is measured above the nose either way


# ------------------------------------------------------------------ (e) refinement
def test_gamma_prime_turns_about_the_axis_through_the_nose():
    init = Ellipsoid.from_angles([0.01, 0.02, 0.03], 0.1, 0.0, 0.4, [0.07, 0.1, 0.1])
    nose = init.to_world([0.0, 0.1, -0.03])
    centers, rots, axes = candidate_ellipsoids(init, nose, [[0.08, 0.3, 0.0, 0.0]])
    turned = Ellipsoid.from_rotation(centers[0], rots[0], axes[0])
    assert np.allclose(turned.to_local(nose), init.to_local(nose))  # the nose keeps its place
    assert np.allclose(turned.w, init.w)
    assert math.acos(np.clip(turned.v @ init.v, -1, 1)) == pytest.approx(0.3)
    assert turned.a == pytest.approx(0.08) and turned.b == pytest.approx(init.b)


def test_refinement_recovers_a_known_spheroid():
    truth = Ellipsoid.from_angles([0.05, -0.02, 0.3], 0.05, 0.0, 0.25, [0.075, 0.1, 0.1])
    theta = RNG.uniform(0, math.pi / 2, 3000)
    phi = RNG.uniform(0, 2 * math.pi, 3000)
    pts = truth.surface_points(theta, phi)  # upper half
    nose = truth.to_world([0.0, 0.1, -0.03])
    # the initial guess: a 1 cm too wide, turned 4 degrees about the nose axis, 8 mm off along v and w
    c0, r0, _ = candidate_ellipsoids(truth, nose, [[0.075, math.radians(4), 0.008, -0.008]])
    init = Ellipsoid.from_rotation(c0[0], r0[0], [0.085, 0.1, 0.1])
    res = refine_ellipsoid(init, nose, pts, generations=60, seed=3)
    assert res.rmsd_history[0] > 0.004
    assert res.rmsd_history[-1] < 2e-4
    assert np.all(np.diff(res.rmsd_history) <= 0)
    assert res.ellipsoid.a == pytest.approx(0.075, abs=5e-4)
    assert np.allclose(res.ellipsoid.center, truth.center, atol=1e-3)
    assert res.generations >= 60 and res.converged is True
    assert res.evaluations == 1 + res.generations * 8
    assert len(res.rmsd_history) == res.generations + 1


def _known_spheroid_problem(seed: int, n: int = 400):
    """Points on the upper half of a known spheroid and an initial guess 1 cm too wide, turned and
    moved (as above), from ``seed``."""
    rng = np.random.default_rng(seed)
    truth = Ellipsoid.from_angles(rng.uniform(-0.1, 0.1, 3), 0.05, 0.0, 0.25, [0.075, 0.1, 0.1])
    pts = truth.surface_points(rng.uniform(0, math.pi / 2, n), rng.uniform(0, 2 * math.pi, n))
    pts = pts + rng.normal(0.0, 0.002, pts.shape)  # a sensor's noise: the optimum is not exact
    nose = truth.to_world([0.0, 0.1, -0.03])
    c0, r0, _ = candidate_ellipsoids(truth, nose, [[0.075, math.radians(4), 0.008, -0.008]])
    return Ellipsoid.from_rotation(c0[0], r0[0], [0.085, 0.1, 0.1]), nose, pts


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cma_seed=st.integers(1, 10**6), tol=st.sampled_from([0.05, 0.02]))
def test_the_refinement_goes_on_until_converged_and_no_longer(seed, cma_seed, tol):
    init, nose, pts = _known_spheroid_problem(seed)
    fixed = refine_ellipsoid(init, nose, pts, generations=10, max_generations=None, seed=cma_seed)
    assert fixed.generations == 10 and fixed.converged is None and len(fixed.rmsd_history) == 11
    res = refine_ellipsoid(init, nose, pts, generations=10, max_generations=400, step_tol=tol, seed=cma_seed)
    assert res.converged is True and 10 <= res.generations < 400
    assert res.evaluations == 1 + 8 * res.generations and len(res.rmsd_history) == res.generations + 1
    # the same CMA-ES run: its first 10 generations are the fixed budget's, bit for bit
    assert np.array_equal(res.rmsd_history[:11], fixed.rmsd_history)
    # a larger cap changes nothing once converged: the run stopped at the first generation it had
    more = refine_ellipsoid(init, nose, pts, generations=10, max_generations=800, step_tol=tol, seed=cma_seed)
    assert more.generations == res.generations and np.array_equal(more.params, res.params)
    if res.generations > 11:
        # one generation short of it (a cap above generations, not the fixed budget), the run is
        # cut by the cap and had not converged
        cut = refine_ellipsoid(
            init, nose, pts, generations=10, max_generations=res.generations - 1, step_tol=tol, seed=cma_seed
        )
        assert cut.converged is False and cut.generations == res.generations - 1
        assert np.array_equal(cut.rmsd_history, res.rmsd_history[:-1])
    # converged means settled: a ten times tighter tolerance moves a, C_v and C_w by less than five of
    # the stopping standard deviations (tol of the 1 cm scale)
    tight = refine_ellipsoid(
        init, nose, pts, generations=10, max_generations=800, step_tol=tol / 10, seed=cma_seed
    )
    assert tight.generations >= res.generations
    assert np.max(np.abs(tight.params[[0, 2, 3]] - res.params[[0, 2, 3]])) < 5 * tol * 0.01


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_generations": -1}, "max_generations"),
        ({"step_tol": 0.0}, "step tolerance"),
        ({"step_tol": float("nan")}, "step tolerance"),
        ({"step_tol": -0.1}, "step tolerance"),
    ],
)
def test_an_impossible_budget_is_refused(kwargs, match):
    init, nose, pts = _known_spheroid_problem(0, n=50)
    with pytest.raises(KnitcapError, match=match):
        refine_ellipsoid(init, nose, pts, generations=5, **kwargs)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 400),
    n_alpha=st.integers(1, 9),
    n_shift=st.integers(1, 9),
)
def test_cylinder_mse_in_place_is_the_plain_formula_bit_for_bit(seed, n, n_alpha, n_shift):
    rng = np.random.default_rng(seed)
    q = rng.normal(0.0, 0.04, (n, 3))
    alphas = rng.uniform(-0.7, 0.7, n_alpha)
    shifts = rng.uniform(0.05, 0.11, n_shift)
    want = np.empty((n_alpha, n_shift))
    for i, a in enumerate(alphas):
        across = q[:, 1] * math.cos(a) + q[:, 2] * math.sin(a)
        dist = np.sqrt(q[None, :, 0] ** 2 + (across[None, :] + shifts[:, None]) ** 2)
        want[i] = np.mean((dist - 0.08) ** 2, axis=1)
    assert np.array_equal(cylinder_mse(q, alphas, shifts, 0.08), want)


def _full_argmin(q, alphas, shifts, radius):
    mse = cylinder_mse(q, alphas, shifts, radius)
    i, j = np.unravel_index(int(np.argmin(mse)), mse.shape)
    return int(i), int(j), float(mse[i, j])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 600),
    n_alpha=st.integers(1, 90),
    n_shift=st.integers(1, 40),
    block_a=st.integers(1, 12),
    block_s=st.integers(1, 12),
    face=st.booleans(),
)
def test_grid_argmin_is_the_whole_grids_argmin_bit_for_bit(seed, n, n_alpha, n_shift, block_a, block_s, face):
    """The branch and bound against np.argmin over every cell: the same cell and the same bits, on
    random points and on noisy patches of a tilted cylinder (where the bound prunes most blocks)."""
    rng = np.random.default_rng(seed)
    if face:  # points on a cylinder of radius 0.08 about an axis tilted by alpha0, 0.08 behind the tip
        alpha0 = rng.uniform(-0.5, 0.5)
        ang, h = rng.uniform(-0.8, 0.8, n), rng.uniform(-0.05, 0.05, n)
        u, across = 0.08 * np.sin(ang), 0.08 * (1.0 - np.cos(ang)) - 0.08
        v = across * math.cos(alpha0) - h * math.sin(alpha0)
        w = across * math.sin(alpha0) + h * math.cos(alpha0)
        q = np.stack([u, v, w], axis=1) + rng.normal(0.0, 0.002, (n, 3))
    else:
        q = rng.normal(0.0, 0.04, (n, 3))
    alphas = np.sort(rng.uniform(-0.7, 0.7, n_alpha))
    shifts = np.sort(rng.uniform(0.05, 0.11, n_shift))
    want = _full_argmin(q, alphas, shifts, 0.08)
    assert grid_argmin(q, alphas, shifts, 0.08, block=(block_a, block_s)) == want
    assert grid_argmin(q, alphas, shifts, 0.08) == want


def test_grid_argmin_breaks_ties_as_argmin_does():
    """Equal cells (a repeated alpha, a repeated shift): the first in C order, as np.argmin."""
    rng = np.random.default_rng(3)
    q = rng.normal(0.0, 0.03, (200, 3))
    alphas = np.repeat(np.radians(np.arange(-40.0, 40.5, 2.0)), 2)
    shifts = np.repeat(np.arange(0.05, 0.11, 0.002), 3)
    want = _full_argmin(q, alphas, shifts, 0.08)
    for block in [(1, 1), (2, 3), (3, 2), (9, 5), (100, 100)]:
        assert grid_argmin(q, alphas, shifts, 0.08, block=block) == want


def test_grid_argmin_on_the_fit_tilt_grid_of_a_cylinder():
    """fit_tilt's own grid (161 alphas, 61 shifts) on a cylinder patch: the whole grid's cell."""
    rng = np.random.default_rng(5)
    ang, h = rng.uniform(-0.8, 0.8, 1500), rng.uniform(-0.06, 0.06, 1500)
    q = np.stack([0.08 * np.sin(ang), 0.08 * (1 - np.cos(ang)) - 0.08, h], axis=1)
    q += rng.normal(0.0, 0.003, q.shape)
    alphas = np.radians(np.arange(-40.0, 40.0 + 1e-9, 0.5))
    shifts = np.arange(0.05, 0.11 + 1e-12, 0.001)
    assert grid_argmin(q, alphas, shifts, 0.08) == _full_argmin(q, alphas, shifts, 0.08)


def test_grid_argmin_with_a_nan_point_is_argmins_nan_rule():
    q = np.random.default_rng(1).normal(0.0, 0.03, (50, 3))
    q[7, 1] = np.nan
    alphas, shifts = np.linspace(-0.5, 0.5, 21), np.linspace(0.05, 0.11, 13)
    i, j, v = grid_argmin(q, alphas, shifts, 0.08)
    assert (i, j) == (0, 0) and math.isnan(v)
    with pytest.raises(ValueError):
        grid_argmin(q[:0], alphas, shifts, 0.08)
