"""Pixels without a reading as free space (knitcap.head.no_return): the pinhole map against the
camera that made the image, and which pixels count (never a hole in the head)."""

from __future__ import annotations

import numpy as np

from knitcap.head.camera import DepthIntrinsics, look_at, pixel_rays
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.no_return import no_return_rays, pinhole_ray_map

INTR = DepthIntrinsics(width=160, height=120, fx=130.0, fy=131.0, cx=81.3, cy=58.9)
CAM = look_at([0.0, 0.6, 0.6], [0.0, 0.0, 0.0])


def _scene(hole: bool):
    """An organised image of a disc of radius 10 cm at the origin (facing the camera) before a wall
    that only covers the left half of the image: the right half has no reading."""
    rays = pixel_rays(INTR)  # optical frame, z = 1
    dirs = rays @ CAM[:3, :3].T
    eye = CAM[:3, 3]
    normal = -CAM[:3, 2]  # the disc faces the camera
    t = ((np.zeros(3) - eye) @ normal) / (dirs @ normal)
    hit = eye + t[:, None] * dirs
    on_disc = np.linalg.norm(hit, axis=1) < 0.10
    col = np.tile(np.arange(INTR.width), INTR.height)
    row = np.repeat(np.arange(INTR.height), INTR.width)
    wall = eye + 1.5 * t[:, None] * dirs
    pts = np.where(on_disc[:, None], hit, np.where((col < INTR.width // 2)[:, None], wall, np.nan))
    if hole:  # lost data inside the disc, and a notch in its rim
        centre = np.argmin(np.linalg.norm(hit, axis=1))
        r0, c0 = divmod(centre, INTR.width)
        pts[(np.abs(row - r0) < 4) & (np.abs(col - c0) < 4)] = np.nan
        rim = on_disc & (np.abs(hit @ CAM[:3, 0] - 0.095) < 0.006) & (np.abs(hit @ CAM[:3, 1]) < 0.01)
        pts[rim] = np.nan
    return (
        pts.reshape(INTR.height, INTR.width, 3),
        on_disc,
        dirs / np.linalg.norm(dirs, axis=1, keepdims=True),
    )


def test_the_pinhole_map_gives_the_rays_of_the_camera_that_made_the_image():
    pts, _, dirs = _scene(hole=False)
    pc = cloud_from_points(pts, viewpoint=CAM[:3, 3])
    assert pc.image_shape == (INTR.height, INTR.width) and len(pc.pixels) == len(pc.points)
    m = pinhole_ray_map(pc.points, pc.pixels, pc.image_shape, pc.viewpoint, rng=np.random.default_rng(0))
    assert m is not None
    row, col = np.divmod(np.arange(INTR.width * INTR.height), INTR.width)
    ray = np.stack([col, row, np.ones_like(col)], axis=1) @ m.T
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    # every pixel, also those without a reading (the right half), against the true camera
    assert np.max(np.degrees(np.arccos(np.clip(np.sum(ray * dirs, axis=1), -1, 1)))) < 0.01
    # a cloud that is not one camera's image gets no map
    shuffled = pc.points[np.random.default_rng(1).permutation(len(pc.points))]
    assert (
        pinhole_ray_map(shuffled, pc.pixels, pc.image_shape, pc.viewpoint, rng=np.random.default_rng(0))
        is None
    )


def test_only_pixels_beside_the_head_count_never_a_hole_in_it():
    for hole in (False, True):
        pts, _, _ = _scene(hole)
        pc = cloud_from_points(pts, viewpoint=CAM[:3, 3])
        head = np.flatnonzero(np.linalg.norm(pc.points, axis=1) < 0.11)
        ends = no_return_rays(
            pc.points, pc.pixels, pc.image_shape, head, pc.viewpoint, rng=np.random.default_rng(0)
        )
        assert len(ends) > 50
        # each ray passes the disc's plane outside the disc, by more than the margin (3 px, at least
        # 2.1 px diagonally: 1.4 cm at 0.85 m) and less than the band (24 px: 16 cm)
        eye, normal = CAM[:3, 3], -CAM[:3, 2]
        d = ends - eye
        cross = eye + d * (((np.zeros(3) - eye) @ normal) / (d @ normal))[:, None]
        r = np.linalg.norm(cross, axis=1)
        assert np.all(r > 0.10 + 0.012) and np.all(r < 0.10 + 0.17)
        # and only on the side without a wall
        assert np.all(cross @ CAM[:3, 0] > -0.02)
    # an unorganised cloud has none
    assert len(no_return_rays(pc.points, None, None, head, pc.viewpoint, rng=np.random.default_rng(0))) == 0


def test_fit_head_with_the_no_return_rays_uses_them_and_the_default_does_not():
    from knitcap.head.mannequin import mannequin_mesh
    from knitcap.head.pipeline import fit_head
    from knitcap.head.prior import back_options
    from knitcap.head.scene import render_scene

    scene = render_scene(mannequin_mesh(table=True), yaw_deg=10.0, seed=3)
    pc = cloud_from_points(scene.frame.points, viewpoint=scene.frame.viewpoint)
    with_rays = fit_head(pc, generations=3, max_generations=None, **back_options("no-return"))
    default = fit_head(pc, generations=3, max_generations=None, **back_options("silhouette"))
    assert with_rays.extra["fit"]["no_return_rays"] > 100
    assert default.extra["fit"]["no_return_rays"] == 0
    for head in (with_rays, default):
        assert 0.06 < head.ellipsoid.a < 0.09 and 0.08 < head.ellipsoid.b < 0.12
