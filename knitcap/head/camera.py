"""A virtual depth camera to test the head pipeline (paper §III, §VII-A): poses, pixel rays and ray
casting of a triangle mesh (trimesh with Embree). The sensors' noise models, and
:func:`knitcap.head.sensors.render_depth` that joins the two, are in :mod:`knitcap.head.sensors`.

Frames: the camera frame is the optical one (x right, y down, z forward); ``camera2world`` maps it
to the world frame, which has +z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.head.fit_defaults import PAPER_CAMERA_DISTANCE_M, PAPER_CAMERA_ELEVATION_DEG

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DepthIntrinsics:
    """A pinhole depth camera (defaults: the Kinect v1's 640 x 480 pixels, fx = fy = 525 px, the
    principal point at the image centre, a 7.5 cm baseline, disparity in 1/8 px steps, depth
    0.4-4.0 m); ``baseline`` and ``disparity_step`` matter to triangulating sensors only."""

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    baseline: float = 0.075
    disparity_step: float = 1.0 / 8.0
    min_depth: float = 0.4
    max_depth: float = 4.0

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


KINECT_V1 = DepthIntrinsics()


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> FloatArray:
    """``camera2world`` (4 x 4) of an optical-frame camera at ``eye`` looking at ``target``, its
    image's "up" (-y) as close to ``up`` as possible."""
    eye = np.asarray(eye, float)
    target = np.asarray(target, float)
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise KnitcapError("camera position and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:
        raise KnitcapError("camera looks along its up vector; choose another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = eye
    return pose


def default_camera_pose(
    target: ArrayLike = (0.0, 0.0, 0.0),
    distance: float = PAPER_CAMERA_DISTANCE_M,
    elevation_deg: float = PAPER_CAMERA_ELEVATION_DEG,
) -> FloatArray:
    """The paper's setup (§VII-A): the camera ``distance`` metres from ``target``, looking
    ``elevation_deg`` down at it, from the +y side (a head at yaw 0 faces +y, i.e. the camera)."""
    target = np.asarray(target, float)
    el = math.radians(elevation_deg)
    eye = target + distance * np.array([0.0, math.cos(el), math.sin(el)])
    return look_at(eye, target)


@dataclass(frozen=True)
class DepthFrame:
    """One rendered frame: the organised cloud ``points`` (H x W x 3, world frame, NaN where invalid),
    the noisy ``depth`` image (H x W, metres, NaN where invalid), the camera pose and intrinsics, and
    the ground-truth pose ``mesh2world`` (4 x 4) of the rendered mesh."""

    points: FloatArray
    depth: FloatArray
    camera2world: FloatArray
    mesh2world: FloatArray
    intrinsics: DepthIntrinsics

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.isfinite(self.depth)

    @property
    def viewpoint(self) -> FloatArray:
        """The camera position in the world frame."""
        return self.camera2world[:3, 3].copy()

    def valid_points(self) -> FloatArray:
        """The valid points as an (n, 3) array."""
        return self.points[self.valid]


def pixel_rays(
    intr: DepthIntrinsics, du: FloatArray | None = None, dv: FloatArray | None = None
) -> FloatArray:
    """Rays (H * W, 3) through the pixel centres (optionally displaced by ``du``, ``dv`` pixels) with
    z = 1, in the optical frame; rows first."""
    v, u = np.mgrid[0 : intr.height, 0 : intr.width].astype(float)
    if du is not None:
        u = u + du
        v = v + dv
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    return rays.reshape(-1, 3)


def cast_rays(
    mesh: Any, origin: ArrayLike, dirs_world: FloatArray
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """First hit of each ray from ``origin`` along the unit ``dirs_world`` on ``mesh``: (hit mask,
    hit points (NaN where none), unit face normals)."""
    origin = np.asarray(origin, float)
    origins = np.broadcast_to(origin, dirs_world.shape)
    tri = mesh.ray.intersects_first(origins, dirs_world)
    hit = tri >= 0
    normals = np.zeros_like(dirs_world)
    points = np.full_like(dirs_world, np.nan)
    if np.any(hit):
        fn = np.asarray(mesh.face_normals)[tri[hit]]
        v0 = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[tri[hit], 0]]
        d = dirs_world[hit]
        denom = np.einsum("ij,ij->i", d, fn)
        denom = np.where(np.abs(denom) < 1e-12, 1e-12, denom)
        t = np.einsum("ij,ij->i", v0 - origin, fn) / denom
        points[hit] = origin + t[:, None] * d
        normals[hit] = fn
    return hit, points, normals


def placement(position: ArrayLike = (0.0, 0.0, 0.0), yaw: float = 0.0) -> FloatArray:
    """``mesh2world`` (4 x 4) that turns a +z-up mesh by ``yaw`` radians about +z and moves its
    origin to ``position``."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = np.asarray(position, float)
    return pose
