"""A virtual Kinect-v1 depth camera to test the head pipeline (paper §III, §VII-A).

The camera ray-casts a triangle mesh (trimesh with Embree) and adds the noise that Nguyen, Izadi
and Lovell measured for the Kinect v1 ("Modeling Kinect sensor noise for improved 3D reconstruction
and tracking", 3DIMPVT 2012):

* axial noise, as a function of the depth z (metres) and the angle theta between the ray and the
  surface normal::

      sigma_z(z, theta) = 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2

  (the first two terms are their fit for 10-60 degrees; the last is their steep-angle term);
* lateral noise, in pixels: ``sigma_L(theta) = 0.8 + 0.035 theta / (pi/2 - theta)``, applied as a
  random displacement of the point on the surface that a pixel samples;
* the depth is then quantised the way the Kinect's disparity is: d = f b / z in pixels rounded to
  1/8 px (baseline b = 0.075 m), z = f b / d.

Pixels whose ray misses, or hits a surface steeper than ``max_incidence`` or outside the depth range,
are invalid (NaN). Frames: the camera frame is the optical one (x right, y down, z forward);
``camera2world`` maps it to the world frame, in which the organised cloud is returned. The world
frame has +z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DepthIntrinsics:
    """A pinhole depth camera like the Kinect v1: 640 x 480 pixels, fx = fy = 525 px, the principal
    point at the image centre, a 7.5 cm baseline, disparity in 1/8 px steps, depth 0.4-4.0 m."""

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


def axial_sigma(z: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Axial noise sigma_z in metres at depth ``z`` (m) and incidence angle ``theta`` (rad), after
    Nguyen, Izadi & Lovell (2012), including their steep-angle term."""
    z = np.asarray(z, float)
    th = np.clip(np.asarray(theta, float), 0.0, math.pi / 2 - 1e-3)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2 + 0.0001 / np.sqrt(z) * th**2 / (math.pi / 2 - th) ** 2


def lateral_sigma_px(theta: ArrayLike) -> FloatArray:
    """Lateral noise sigma_L in pixels at incidence angle ``theta`` (rad), after Nguyen et al."""
    th = np.clip(np.asarray(theta, float), 0.0, math.pi / 2 - 1e-3)
    return 0.8 + 0.035 * th / (math.pi / 2 - th)


def quantize_depth(z: ArrayLike, intrinsics: DepthIntrinsics = KINECT_V1) -> FloatArray:
    """Round the disparity f b / z to the sensor's sub-pixel step and convert it back to depth."""
    z = np.asarray(z, float)
    fb = intrinsics.fx * intrinsics.baseline
    step = intrinsics.disparity_step
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.round(fb / z / step) * step
        return np.where(d > 0, fb / d, np.nan)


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
    target: ArrayLike = (0.0, 0.0, 0.0), distance: float = 0.9, elevation_deg: float = 45.0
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


def _pixel_rays(intr: DepthIntrinsics, du: FloatArray | None = None, dv: FloatArray | None = None):
    v, u = np.mgrid[0 : intr.height, 0 : intr.width].astype(float)
    if du is not None:
        u = u + du
        v = v + dv
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    return rays.reshape(-1, 3)


def _cast(mesh, origin: FloatArray, dirs_world: FloatArray):
    """First hit of each ray: (hit mask, hit points, unit face normals)."""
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


def render_depth(
    mesh: Any,
    camera2world: ArrayLike,
    *,
    mesh2world: ArrayLike | None = None,
    intrinsics: DepthIntrinsics = KINECT_V1,
    noise: bool = True,
    quantize: bool = True,
    max_incidence_deg: float = 80.0,
    rng: np.random.Generator | int | None = 0,
) -> DepthFrame:
    """Render ``mesh`` (a ``trimesh.Trimesh`` in its own frame, placed by ``mesh2world``) with the
    virtual Kinect at ``camera2world``: ray casting, Nguyen-Izadi-Lovell noise, disparity
    quantisation (see the module docstring). Returns the organised cloud in the world frame."""
    import trimesh

    rng = np.random.default_rng(rng)
    cam = np.asarray(camera2world, float)
    m2w = np.eye(4) if mesh2world is None else np.asarray(mesh2world, float)
    if cam.shape != (4, 4) or m2w.shape != (4, 4):
        raise KnitcapError("camera2world and mesh2world must be 4 x 4 matrices")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise KnitcapError("render_depth needs a non-empty triangle mesh")
    world_mesh = mesh.copy()
    world_mesh.apply_transform(m2w)
    # Cast in the camera frame: the rays start at the origin.
    cam_mesh = world_mesh.copy()
    cam_mesh.apply_transform(np.linalg.inv(cam))
    origin = np.zeros(3)
    rays = _pixel_rays(intrinsics)
    dirs = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    hit, pts, nrm = _cast(cam_mesh, origin, dirs)
    cos_inc = np.abs(np.einsum("ij,ij->i", dirs, nrm))
    theta = np.arccos(np.clip(cos_inc, 0.0, 1.0))
    if noise:
        # Lateral noise: each pixel samples the surface at a randomly displaced image position.
        sig_l = np.where(hit, lateral_sigma_px(theta), 0.8)
        du = rng.normal(0.0, 1.0, hit.size) * sig_l
        dv = rng.normal(0.0, 1.0, hit.size) * sig_l
        shape = (intrinsics.height, intrinsics.width)
        rays_j = _pixel_rays(intrinsics, du.reshape(shape), dv.reshape(shape))
        dirs_j = rays_j / np.linalg.norm(rays_j, axis=1, keepdims=True)
        hit, pts, nrm = _cast(cam_mesh, origin, dirs_j)
        cos_inc = np.abs(np.einsum("ij,ij->i", dirs_j, nrm))
        theta = np.arccos(np.clip(cos_inc, 0.0, 1.0))
    z = np.where(hit, pts[:, 2], np.nan)
    if noise:
        z = z + rng.normal(0.0, 1.0, z.size) * np.where(hit, axial_sigma(np.where(hit, z, 1.0), theta), 0.0)
    if quantize:
        z = quantize_depth(z, intrinsics)
    bad = ~hit | (theta > math.radians(max_incidence_deg)) | ~(z >= intrinsics.min_depth)
    bad |= ~(z <= intrinsics.max_depth)
    z = np.where(bad, np.nan, z)
    # Back-project through the pixel centres (where the sensor reports the point).
    local = rays * z[:, None]
    world = local @ cam[:3, :3].T + cam[:3, 3]
    shape = (intrinsics.height, intrinsics.width)
    return DepthFrame(
        points=world.reshape(*shape, 3),
        depth=z.reshape(shape),
        camera2world=cam,
        mesh2world=m2w,
        intrinsics=intrinsics,
    )


def placement(position: ArrayLike = (0.0, 0.0, 0.0), yaw: float = 0.0) -> FloatArray:
    """``mesh2world`` (4 x 4) that turns a +z-up mesh by ``yaw`` radians about +z and moves its
    origin to ``position``."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = np.asarray(position, float)
    return pose
