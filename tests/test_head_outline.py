"""The head's outline as a constraint (knitcap.head.outline): the gap between a ray and an ellipsoid
against independent computations, and which pixels make the outline, in organised and unorganised
clouds of a sphere before a wall."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.camera import DepthIntrinsics, look_at, pixel_rays
from knitcap.head.outline import Outline, outline_rays, virtual_image

unit = st.floats(-1.0, 1.0)


def _frame(ell: Ellipsoid):
    return ell.center[None], ell.head2world[None], ell.semi_axes[None]


@settings(max_examples=60, deadline=None)
@given(
    r=st.floats(0.05, 0.15),
    miss=st.floats(-0.04, 0.04),
    ux=unit,
    uy=st.floats(-1.0, -0.05),
    uz=st.floats(0.05, 1.0),
)
def test_gap_is_the_ray_distance_for_a_sphere(r, miss, ux, uy, uz):
    """For a sphere the gap is exactly the line's distance from the centre minus the radius, as
    long as the nearest point is in the upper back quarter (z >= 0, y <= 0); elsewhere it is 0."""
    u = np.array([ux, uy, uz])
    if np.linalg.norm(u) < 0.1:
        return
    u /= np.linalg.norm(u)  # the direction from the centre to the ray's nearest point (upper half)
    d = np.cross(u, [0.3, -0.5, 0.8])
    d /= np.linalg.norm(d)
    nearest = (r + miss) * u
    origin = nearest - 0.8 * d
    sphere = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [r, r, r])
    gap = Outline(origin, (nearest + 0.3 * d)[None]).tangency(*_frame(sphere))[0, 0]
    assert abs(gap - miss) < 1e-9
    for flip in (np.array([1.0, -1.0, 1.0]), np.array([1.0, 1.0, -1.0])):  # in front, below
        g = Outline(origin * flip, ((nearest + 0.3 * d) * flip)[None]).tangency(*_frame(sphere))[0, 0]
        assert g == 0.0


@settings(max_examples=60, deadline=None)
@given(
    a=st.floats(0.06, 0.09),
    b=st.floats(0.08, 0.12),
    theta=st.floats(0.1, 1.4),
    phi=st.floats(3.2, 6.2),  # behind the centre (y < 0)
    turn=st.floats(0.0, 6.28),
    yaw=st.floats(-1.0, 1.0),
)
def test_gap_sign_against_sampling_the_ray(a, b, theta, phi, turn, yaw):
    """The gap is zero for a ray tangent at an upper-half point, and its sign says whether the ray
    meets the ellipsoid, as a dense sampling of the ray's implicit values says (points in the upper
    back quarter, where the gap counts)."""
    ell = Ellipsoid.from_angles([0.01, -0.02, 0.03], 0.1, 0.2, yaw, [a, b, b])
    axes = ell.semi_axes
    # an upper-half surface point, its normal, a tangent direction there
    local = axes * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    n = local / axes**2
    n /= np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    tdir = np.cos(turn) * t1 + np.sin(turn) * t2
    rot = ell.head2world
    p = ell.center + rot @ local
    dw = rot @ tdir
    tangent = Outline(p - 0.7 * dw, (p + 0.2 * dw)[None]).tangency(*_frame(ell))[0, 0]
    assert abs(tangent) < 1e-9
    for shift in (-0.01, 0.01):  # move the ray along the normal: inside (crosses), outside (misses)
        q = p + shift * (rot @ n)
        gap = Outline(q - 0.7 * dw, (q + 0.2 * dw)[None]).tangency(*_frame(ell))[0, 0]
        ts = np.linspace(-2.0, 2.0, 40001)
        line = (q - 0.7 * dw)[None] + ts[:, None] * dw[None]
        implicit = np.sum((((line - ell.center) @ rot) / axes) ** 2, axis=1)
        meets = implicit.min() < 1.0
        # the nearest point of the line (in the scaled metric) decides the upper half
        if gap != 0.0:
            assert (gap < 0) == meets
            assert 0.2 * abs(shift) < abs(gap) < 5 * abs(shift)


INTR = DepthIntrinsics(width=200, height=160, fx=180.0, fy=180.0, cx=99.5, cy=79.5)
EYE = np.array([0.0, -0.6, 0.6])
CAM = look_at(EYE, [0.0, 0.0, 0.0])
R = 0.09


def _sphere_scene(wall: bool):
    """An organised image of a sphere of radius R at the origin, before a wall 1.2 m behind it
    (or nothing: no reading past the sphere); the bottom rows see a "neck" plane at the sphere's
    depth, whose border with the sphere is not an outline."""
    dirs = pixel_rays(INTR) @ CAM[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    b = dirs @ EYE
    disc = b * b - (EYE @ EYE - R * R)
    t_sph = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    pts = EYE + t_sph[:, None] * dirs
    miss = ~np.isfinite(t_sph)
    behind = EYE + 2.0 * dirs
    pts[miss] = behind[miss] if wall else np.nan
    return pts.reshape(INTR.height, INTR.width, 3)


def test_outline_rays_graze_the_sphere():
    """Organised image, wall behind or no reading: every outline ray passes within a pixel of the
    sphere's surface (it grazes it), and the rays go all round the sphere."""
    for wall in (True, False):
        img = _sphere_scene(wall)
        flat = img.reshape(-1, 3)
        ok = np.all(np.isfinite(flat), axis=1)
        pts = flat[ok]
        head = np.flatnonzero(np.linalg.norm(pts, axis=1) < R + 1e-6)
        out = outline_rays(pts, head, EYE, pixels=np.flatnonzero(ok), shape=img.shape[:2])
        assert len(out) > 50
        d = out.ends - EYE
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        # distance of the ray's line from the centre
        dist = np.linalg.norm(np.cross(d, -EYE), axis=1)
        pixel = 0.85 / INTR.fx  # a pixel's width at the sphere's distance (m)
        assert np.all(dist <= R + 1e-9)
        assert np.all(R - dist < 2.5 * pixel)
        angles = np.arctan2(out.ends @ CAM[:3, 1], out.ends @ CAM[:3, 0])
        assert np.ptp(angles) > 5.5  # all round


def test_an_unorganised_cloud_gives_the_same_outline():
    """The same sphere as an n x 3 cloud (shuffled, no pixels): the virtual image finds its outline,
    grazing as closely."""
    img = _sphere_scene(True).reshape(-1, 3)
    pts = img[np.random.default_rng(3).permutation(len(img))]
    head = np.flatnonzero(np.linalg.norm(pts, axis=1) < R + 1e-6)
    out = outline_rays(pts, head, EYE)
    assert len(out) > 50
    d = out.ends - EYE
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = np.linalg.norm(np.cross(d, -EYE), axis=1)
    assert np.all(R - dist < 3.0 * 0.85 / INTR.fx)


def test_the_cut_at_the_neck_is_not_an_outline():
    """Points of the same object below the head (a neck plane right beside the head's lower
    border, at its depth) make no outline rays: only the border toward what is behind counts."""
    img = _sphere_scene(True).reshape(INTR.height, INTR.width, 3)
    flat = img.reshape(-1, 3).copy()
    on_sphere = np.linalg.norm(flat, axis=1) < R + 1e-6
    low = on_sphere & (flat[:, 2] < 0.0)  # the lower half is "neck": the same object, not the head
    head_pts = on_sphere & ~low
    out = outline_rays(flat, np.flatnonzero(head_pts), EYE, pixels=np.arange(len(flat)), shape=img.shape[:2])
    assert len(out) > 30
    # every outline ray grazes the sphere: none comes from the head's border with the neck, whose
    # rays pass through the sphere well inside its silhouette
    d = out.ends - EYE
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = np.linalg.norm(np.cross(d, -EYE), axis=1)
    assert np.all(R - dist < 2.5 * 0.85 / INTR.fx)
    # while the border with the neck is long: it would have given many rays
    border_rows = np.unique(np.flatnonzero(head_pts) // INTR.width)
    assert len(border_rows) > 10


def test_virtual_image_keeps_the_nearest_point_of_a_pixel():
    vp = np.zeros(3)
    near = np.array([[0.0, 0.0, 1.0]])
    far = np.array([[0.0, 0.0, 2.0]])
    grid = np.stack(np.meshgrid(np.linspace(-0.1, 0.1, 21), np.linspace(-0.1, 0.1, 21)), -1).reshape(-1, 2)
    plane = np.column_stack([grid, np.ones(len(grid))])
    pts = np.concatenate([far, near, plane[1:]])
    pix, shape, idx = virtual_image(pts, vp, [0.0, 0.0, 1.0], pitch=0.01)
    assert len(np.unique(pix)) == len(pix)
    assert 0 not in idx  # the far point shares the near point's pixel and loses it
    assert shape[0] == shape[1]


def test_the_fit_uses_the_outline_of_organised_and_unorganised_clouds():
    """fit_head finds the outline in a rendered frame both as an image and as an n x 3 cloud (the
    virtual image), records the rays, and the two fits agree; ``outline=False`` uses none."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.mannequin import mannequin_mesh
    from knitcap.head.pipeline import fit_head
    from knitcap.head.scene import render_scene

    f = render_scene(mannequin_mesh(table=True), head_position=(0.03, 0.02, 0.0), yaw_deg=8.0, seed=5).frame
    # the default budget: at 12 generations the search has not settled, and the 0.09 mm by which
    # the organised cloud's face search (its veils left out) moves the nose tip moved b by 4 mm
    organised = fit_head(cloud_from_points(f.points, viewpoint=f.viewpoint))
    flat = f.points.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    loose = fit_head(cloud_from_points(flat, viewpoint=f.viewpoint))
    off = fit_head(
        cloud_from_points(f.points, viewpoint=f.viewpoint),
        generations=12,
        max_generations=None,
        outline=False,
    )
    assert organised.extra["fit"]["outline_rays"] > 100
    assert loose.extra["fit"]["outline_rays"] > 100
    assert off.extra["fit"]["outline_rays"] == 0
    assert abs(organised.ellipsoid.b - loose.ellipsoid.b) < 0.002  # measured: 0.7 mm
    # 1.5 mm: the organised cloud's flying-pixel mask (without it and the veils, 0.1 mm)
    assert abs(organised.ellipsoid.a - loose.ellipsoid.a) < 0.0025


def test_without_a_viewpoint_no_rays_from_the_camera_are_used(tmp_path, capsys):
    """A cloud with no viewpoint: the outline and the free space would be rays from a made-up camera
    (the origin), so the fit uses neither, and the CLI says so in one line."""
    from knitcap.cli import main
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.mannequin import mannequin_mesh
    from knitcap.head.pipeline import fit_head
    from knitcap.head.scene import render_scene

    f = render_scene(mannequin_mesh(table=True), head_position=(0.0, 0.0, 0.0), yaw_deg=5.0, seed=2).frame
    flat = f.points.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    head = fit_head(cloud_from_points(flat), generations=4, max_generations=None)
    assert head.extra["fit"]["outline_rays"] == 0
    assert head.extra["fit"]["silhouette_rays"] == 0
    path = tmp_path / "noview.npy"
    np.save(path, flat)
    capsys.readouterr()
    assert (
        main(
            [
                "fit-head",
                str(path),
                "--out",
                str(tmp_path / "h.json"),
                "--generations",
                "4",
                "--max-generations",
                "4",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "no viewpoint" in err and "--viewpoint" in err
    assert (
        main(
            [
                "fit-head",
                str(path),
                "--out",
                str(tmp_path / "p.json"),
                "--generations",
                "4",
                "--max-generations",
                "4",
                "--back",
                "paper",
            ]
        )
        == 0
    )
    assert "no viewpoint" not in capsys.readouterr().err


def _silhouette(ell_axes: np.ndarray, origin: np.ndarray, inward: float, n: int) -> np.ndarray:
    """Points where the rays from ``origin`` graze an axis-aligned ellipsoid at the origin (its
    silhouette, in the upper back quarter), each moved ``inward`` (m) along the surface normal: the
    rays through them cross the ellipsoid when ``inward`` > 0."""
    o = origin / ell_axes  # in scaled coordinates the ellipsoid is the unit sphere
    c = o / (o @ o)
    r = np.sqrt(1.0 - 1.0 / (o @ o))
    e1 = np.cross(o, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(o / np.linalg.norm(o), e1)
    t = np.linspace(0.0, 2 * np.pi, 4 * n, endpoint=False)
    x = (c + r * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)) * ell_axes
    x = x[(x[:, 1] <= 0.0) & (x[:, 2] >= 0.0)][:n]
    normal = x / ell_axes**2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return x - inward * normal


def test_the_cap_keeps_notch_floors_from_shrinking_the_fit():
    """Rays that cross the head by 4 cm (the floor of a notch that lost data bites into the
    outline) pull b = c down without the cap and not with it (knitcap.head.outline.OUTLINE_CAP);
    the visible points are the upper front only, so that the outline alone sizes the back."""
    from knitcap.head.outline import OUTLINE_CAP
    from knitcap.head.refine import refine_ellipsoid

    rng = np.random.default_rng(4)
    axes = np.array([0.075, 0.1, 0.1])
    camera = np.array([0.0, 0.64, 0.64])  # in front of the face (+y), 45 degrees above
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = (u * axes)[(u[:, 1] > 0.3) & (u[:, 2] > 0.0)]
    good = _silhouette(axes, camera, 0.0, 90)
    bad = _silhouette(axes, camera, 0.04, 400)[::10]  # a notch's floor: a few of the rays
    assert len(good) > 30 and len(bad) > 5
    outline = Outline(camera, np.vstack([good, bad]))
    truth = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, axes)
    gap = outline.tangency(*_frame(truth))[0]
    np.testing.assert_allclose(gap[: len(good)], 0.0, atol=1e-9)  # tangent, as built
    assert np.all(gap[len(good) :] < -0.02)
    init = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.106, 0.106])
    nose = np.array([0.0, 0.1, 0.0])
    b = {}
    for cap in (None, OUTLINE_CAP):
        ref = refine_ellipsoid(init, nose, pts, generations=80, max_generations=None, seed=3, outline=outline,
                               outline_weight=0.125, outline_cap=cap)  # fmt: skip
        b[cap] = ref.ellipsoid.b
    assert abs(b[OUTLINE_CAP] - 0.1) < 0.004, b
    assert b[None] < b[OUTLINE_CAP] - 0.004, b
