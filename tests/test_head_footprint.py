"""The objective's point weights and flying pixels (knitcap.head.footprint), against independent
computations: the area of a sphere's zones (closed form), the sphere's radial normals, a brute-force
3 x 3 window, and the time-of-flight model's own mixing (knitcap.head.sensors.flying_pixels)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.camera import DepthIntrinsics, pixel_rays
from knitcap.head.footprint import VEIL_DEG, flying_pixel_mask, footprint_weights, point_normals, veil_mask
from knitcap.head.refine import mean_squared_distance, refine_ellipsoid


def _sphere_seen(radius: float, distance: float, off: tuple[float, float], fine: bool = False):
    """The pixels' hits on a sphere of ``radius`` at ``distance`` along the optical axis (shifted by
    ``off`` across it), seen by a pinhole camera at the origin (640 x 480, f = 525 px; ``fine``:
    640 x 640, f such that the sphere is 170 px in radius): points, the sphere's centre."""
    f = 170.0 * distance / radius
    intr = (
        DepthIntrinsics(width=640, height=640, fx=f, fy=f, cx=319.5, cy=319.5) if fine else DepthIntrinsics()
    )
    d = pixel_rays(intr)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    c = np.array([off[0], off[1], distance])
    b = d @ c
    disc = b * b - (c @ c - radius * radius)
    hit = disc > 0
    t = b[hit] - np.sqrt(disc[hit])
    return d[hit] * t[:, None], c


@settings(max_examples=25, deadline=None)
@given(
    radius=st.floats(0.06, 0.12),
    distance=st.floats(0.7, 1.2),
    ox=st.floats(-0.05, 0.05),
    oy=st.floats(-0.05, 0.05),
    split=st.floats(0.3, 0.7),
)
def test_weights_give_each_zone_of_a_sphere_its_area(radius, distance, ox, oy, split):
    """The weights of two zones of a sphere (by the angle psi between a point's radius and the
    direction to the camera) are in the ratio of the zones' areas, 2 pi r^2 (cos psi1 - cos psi2),
    where the counts of points are not (the camera samples the zone facing it more densely). A
    fine camera (the sphere 170 px in radius whatever its size and distance), so that the zones'
    pixel sums are close to their integrals; the weights of every 3rd pixel. (A hypothesis run of
    an earlier version, without the solid angle's cos^3 and at f = 1,200 px, found a small sphere
    off the axis whose ratio was 3.4 % off.)"""
    every, c = _sphere_seen(radius, distance, (ox, oy), fine=True)
    pts = every[::3]
    sphere = Ellipsoid.from_rotation(c, np.eye(3), [radius, radius, radius])
    w = footprint_weights(pts, every, np.zeros(3), sphere, max_incidence_deg=89.0)
    to_cam = -c / np.linalg.norm(c)
    psi = np.arccos(np.clip((pts - c) @ to_cam / radius, -1.0, 1.0))
    # both zones well inside the rim (incidence < 60 deg), so that no weight is bounded
    inc = np.arccos(
        np.clip(
            np.abs(np.einsum("ij,ij->i", (pts - c) / radius, pts / np.linalg.norm(pts, axis=1)[:, None])),
            0,
            1,
        )
    )
    top = float(np.min(psi[inc > math.radians(60.0)]))
    mid = split * top
    z1, z2 = psi < mid, (psi >= mid) & (psi < top)
    area_ratio = (1.0 - math.cos(mid)) / (math.cos(mid) - math.cos(top))
    # a pixel's solid angle falls as cos^3 of its ray's angle to the optical axis (+z), which the
    # weights take as constant (module docstring): the pixel's area is the weight times that
    solid = (pts[:, 2] / np.linalg.norm(pts, axis=1)) ** 3
    assert (w * solid)[z1].sum() / (w * solid)[z2].sum() == pytest.approx(area_ratio, rel=0.03)
    # the plain count is off by far more than the tolerance: the weights are what makes it right
    assert abs(z1.sum() / z2.sum() / area_ratio - 1.0) > 0.2


@settings(max_examples=25, deadline=None)
@given(radius=st.floats(0.06, 0.12), distance=st.floats(0.7, 1.2))
@example(radius=0.06, distance=1.079261)  # the densest search's worst (below)
@example(radius=0.06, distance=1.155922273711004)  # a fresh clone's failure under the 9 degrees before
def test_point_normals_of_a_sphere_are_radial(radius, distance):
    """The normals from the 16 nearest points are the sphere's radii."""
    pts, c = _sphere_seen(radius, distance, (0.0, 0.0))
    sample = pts[:: max(len(pts) // 300, 1)]
    n = point_normals(sample, pts)
    radial = (sample - c) / radius
    dot = np.abs(np.einsum("ij,ij->i", n, radial))
    view = sample / np.linalg.norm(sample, axis=1, keepdims=True)
    inside = np.abs(np.einsum("ij,ij->i", radial, view)) > math.cos(math.radians(75.0))
    # within 2.6 degrees of the radius where the point has neighbours on every side; at the rim
    # (incidence beyond 75 degrees) they lie on one side only, and within 11 degrees. The rim's worst
    # is a grazing point (incidence 87-90 degrees) of the smallest sphere, and it jumps with where
    # the pixels fall. A grid was not enough to bound it: 7.97 degrees on 13 x 11 points of the
    # ranges, then hypothesis found 8.15 and 9.14 (r 0.06 m, 1.156 m) in fresh clones on 24 and 25 Dec.
    # Searched densely (25 Dec: 13 x 101 and 2,001 distances at r 0.06, 1,001 more within 0.5 mm of
    # the worst, 1,500 random draws with r below 0.0625), the largest was 9.52 degrees (r 0.06 m,
    # 1.0793 m).
    assert np.all(dot[inside] > 0.999)
    assert np.all(dot > math.cos(math.radians(11.0)))


def test_weights_are_bounded_at_the_largest_incidence():
    """Past the largest incidence the weight stops growing: r^2 / cos(max) at most, mean 1."""
    pts, c = _sphere_seen(0.1, 1.0, (0.0, 0.0))
    sphere = Ellipsoid.from_rotation(c, np.eye(3), [0.1, 0.1, 0.1])
    r2 = np.sum(pts * pts, axis=1)
    for deg in (60.0, 75.0):
        w = footprint_weights(pts, pts, np.zeros(3), sphere, max_incidence_deg=deg)
        raw = w / (r2 / r2.mean())  # the 1 / cos part, up to the mean's constant
        assert np.mean(w) == pytest.approx(1.0)
        assert raw.max() / raw.min() <= 1.0 / math.cos(math.radians(deg)) * 1.001


def _brute_force_flying(rng_img: np.ndarray, jump: float) -> np.ndarray:
    h, w = rng_img.shape
    out = np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            z = rng_img[i, j]
            if not np.isfinite(z):
                continue
            win = rng_img[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
            win = win[np.isfinite(win)]
            out[i, j] = (z - win.min() > jump) and (win.max() - z > jump)
    return out


def _assert_matches(mask, want, g):
    """``mask(subset)`` (a 3 x 3-window mask of every point, or of the points ``subset`` indexes)
    equals the brute force's ``want``, for all the points and for a random subset of them (judged
    within their bounding box, against all their neighbours)."""
    assert np.array_equal(mask(None), want)
    subset = np.flatnonzero(g.uniform(size=len(want)) < 0.3)
    assert np.array_equal(mask(subset), want[subset])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), jump=st.floats(0.005, 0.05), holes=st.floats(0.0, 0.4))
def test_flying_pixel_mask_against_a_brute_force_window(seed, jump, holes):
    g = np.random.default_rng(seed)
    shape = (int(g.integers(3, 12)), int(g.integers(3, 12)))
    ranges = g.uniform(0.8, 1.0, shape)
    ranges[g.uniform(size=shape) < holes] = np.nan
    pix = np.flatnonzero(np.isfinite(ranges))
    dirs = g.normal(size=(len(pix), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    vp = np.array([0.2, -0.1, 0.3])
    pts = vp + dirs * ranges.flat[pix][:, None]
    want = _brute_force_flying(ranges, jump).flat[pix]
    _assert_matches(lambda subset: flying_pixel_mask(pts, pix, shape, vp, jump=jump, subset=subset), want, g)


def test_the_tof_models_mixed_pixels_are_found_and_nothing_else():
    """A disc 1 m away before a wall at 2 m, mixed by the time-of-flight model: every pixel the
    model left alone is kept, and most mixed pixels that lie well between the two surfaces are found
    (87.5 % on this seed: the rest have a mixed neighbour still farther or nearer, which the window
    takes for the surface)."""
    from knitcap.head.sensors import flying_pixels

    v, u = np.mgrid[0:120, 0:160]
    disc = (u - 80.0) ** 2 + (v - 60.0) ** 2 < 40.0**2
    z = np.where(disc, 1.0, 2.0)
    mixed = flying_pixels(z, np.random.default_rng(3))
    changed = np.abs(mixed - z) > 1e-12
    assert changed.sum() > 200
    intr = DepthIntrinsics(width=160, height=120, cx=79.5, cy=59.5)
    rays = pixel_rays(intr)
    pts = rays * mixed.reshape(-1, 1)
    rng_img = np.linalg.norm(pts, axis=1).reshape(z.shape)
    got = flying_pixel_mask(pts, np.arange(z.size), z.shape, np.zeros(3)).reshape(z.shape)
    assert not np.any(got & ~changed)
    between = changed & (np.abs(mixed - 1.0) > 0.1) & (np.abs(mixed - 2.0) > 0.1)
    assert np.isfinite(rng_img).all()
    assert got[between].mean() > 0.8


def _brute_force_veil(img: np.ndarray, vp: np.ndarray, deg: float) -> np.ndarray:
    """Per pixel, by loops and angles: is one of its 8 neighbours within ``deg`` of its viewing
    ray, on the camera's side?"""
    h, w, _ = img.shape
    out = np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            p = img[i, j]
            if not np.all(np.isfinite(p)):
                continue
            ray = (p - vp) / np.linalg.norm(p - vp)
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di, dj) == (0, 0) or not (0 <= a < h and 0 <= b < w):
                        continue
                    q = img[a, b]
                    if not np.all(np.isfinite(q)) or np.linalg.norm(q - p) == 0:
                        continue
                    seg = (q - p) / np.linalg.norm(q - p)
                    angle = math.degrees(math.acos(np.clip(-seg @ ray, -1.0, 1.0)))  # from -ray
                    out[i, j] |= angle < deg
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), deg=st.floats(2.0, 30.0), holes=st.floats(0.0, 0.4))
def test_veil_mask_against_brute_force_angles(seed, deg, holes):
    g = np.random.default_rng(seed)
    shape = (int(g.integers(3, 12)), int(g.integers(3, 12)))
    h, w = shape
    intr = DepthIntrinsics(width=w, height=h, cx=w / 2, cy=h / 2, fx=20.0, fy=20.0)
    ranges = np.where(g.uniform(size=shape) < 0.3, g.uniform(0.8, 1.2, shape), 1.0)  # jumps
    vp = np.array([0.2, -0.1, 0.3])
    img = (vp + pixel_rays(intr) * ranges.reshape(-1, 1)).reshape(*shape, 3)
    img[g.uniform(size=shape) < holes] = np.nan
    pix = np.flatnonzero(np.isfinite(img[..., 0]))
    pts = img.reshape(-1, 3)[pix]
    want = _brute_force_veil(img, vp, deg).flat[pix]
    _assert_matches(lambda subset: veil_mask(pts, pix, shape, vp, max_angle_deg=deg, subset=subset), want, g)


@pytest.mark.parametrize("incidence", [0.0, 45.0, 70.0, 80.0, 85.0, 88.0])
def test_a_plane_is_a_veil_only_past_90_degrees_less_the_veil_angle(incidence):
    """A plane 1 m away turned about the vertical axis by ``incidence`` (at the image's centre):
    its points are veils where the local incidence exceeds 90 - VEIL_DEG degrees, never before."""
    intr = DepthIntrinsics(width=64, height=48, cx=31.5, cy=23.5, fx=60.0, fy=60.0)
    rays = pixel_rays(intr)
    a = math.radians(incidence)
    normal = np.array([math.sin(a), 0.0, -math.cos(a)])  # the camera looks along +z
    t = (np.array([0.0, 0.0, 1.0]) @ normal) / (rays @ normal)
    pts = rays * t[:, None]
    local = np.degrees(np.arccos(np.abs(rays @ normal) / np.linalg.norm(rays, axis=1)))
    ok = (t > 0) & (local < 89.5)
    pix = np.flatnonzero(ok)
    got = veil_mask(pts[ok], pix, (48, 64), np.zeros(3))
    assert not np.any(got & (local[ok] < 90.0 - VEIL_DEG - 1.0))
    assert np.all(got[local[ok] > 90.0 - VEIL_DEG + 1.0])


def test_the_tof_models_mixed_pixels_in_front_of_the_far_surface_are_veils():
    """A disc 1 m away before a wall at 1.2 m, mixed by the time-of-flight model: the disc's own
    pixels, the real edge included, are all kept; most of the wall's pixels mixed to more than 5 mm
    in front of it and 40 mm behind the disc are found; nothing else but the wall's pixels beside
    the edge."""
    from knitcap.head.sensors import flying_pixels

    v, u = np.mgrid[0:120, 0:160]
    disc = (u - 80.0) ** 2 + (v - 60.0) ** 2 < 40.0**2
    z = np.where(disc, 1.0, 1.2)
    mixed = flying_pixels(z, np.random.default_rng(5))
    changed = np.abs(mixed - z) > 1e-12
    intr = DepthIntrinsics(width=160, height=120, cx=79.5, cy=59.5)
    pts = pixel_rays(intr) * mixed.reshape(-1, 1)
    got = veil_mask(pts, np.arange(z.size), z.shape, np.zeros(3)).reshape(z.shape)
    assert not np.any(got & disc & ~changed)  # the near end of every jump stays
    pulled = changed & ~disc & (1.2 - mixed > 0.005) & (mixed - 1.0 > 0.04)
    # most of the wall's pixels mixed well in front of it (78 % of 253 on this seed: the rest have
    # a disc neighbour the model pushed back towards the wall, so the jump to it is no veil)
    assert pulled.sum() > 100 and got[pulled].mean() > 0.7
    # what else goes is the wall's band beside the disc's edge (a shadow filter's far side)
    from scipy.ndimage import distance_transform_edt

    assert distance_transform_edt(~disc)[got & ~disc].max() <= 3.0  # the mixed band and its far side


def test_weighted_mean_is_the_mean_over_repeated_points():
    """Integer weights give the plain mean over the points repeated that many times."""
    g = np.random.default_rng(0)
    p = g.normal(scale=0.1, size=(40, 3))
    reps = g.integers(0, 4, 40)
    reps[0] = 1
    ell = Ellipsoid.from_angles([0.01, -0.02, 0.03], 0.2, 0.1, -0.3, [0.07, 0.1, 0.09])
    frame = (ell.center[None], ell.head2world[None], ell.semi_axes[None])
    weighted = mean_squared_distance(p, *frame, weights=reps.astype(float))
    plain = mean_squared_distance(np.repeat(p, reps, axis=0), *frame)
    assert weighted == pytest.approx(plain, rel=1e-12)


@pytest.mark.parametrize(
    "weights",
    [np.ones(5), np.full(50, np.nan), -np.ones(50), np.zeros(50)],
    ids=["short", "nan", "negative", "zero"],
)
def test_bad_weights_are_refused(weights):
    g = np.random.default_rng(1)
    ell = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.07, 0.1, 0.1])
    pts = g.normal(scale=0.1, size=(50, 3))
    with pytest.raises(KnitcapError, match="weights"):
        refine_ellipsoid(ell, [0.0, 0.1, 0.0], pts, generations=1, weights=weights)
