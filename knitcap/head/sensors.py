"""The depth sensors users have, as noise models on the virtual camera (issue 14, item 4).

``render_depth(mesh, camera2world, sensor=...)`` casts one ray per pixel (:mod:`knitcap.head.camera`)
and turns the true depths into what the sensor reports. Invalid pixels are NaN.

``kinect1``: structured light (Kinect v1, 640 x 480, fx = fy = 525 px, 0.4-4 m). Nguyen, Izadi &
Lovell, "Modeling Kinect sensor noise for improved 3D reconstruction and tracking" (3DIMPVT 2012):
axial sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) theta^2 / (pi/2 - theta)^2 m (theta
the incidence angle) and lateral sigma_L = 0.8 + 0.035 theta / (pi/2 - theta) px, applied by casting
each pixel's ray through a randomly displaced image point; the depth is quantised to 1/8 px of
disparity with a 7.5 cm baseline (Khoshelham & Elberink, Sensors 12, 2012). Surfaces steeper than
80 degrees are invalid.

``kinect2``: time of flight (Kinect v2, 512 x 424, fx = fy = 365 px, 0.5-4.5 m). Axial noise after
Fankhauser et al., "Kinect v2 for mobile robot navigation: evaluation and modeling" (ICAR 2015):
sigma_z = 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 theta^2 / (pi/2 - theta)^2 mm (z in m). The two
time-of-flight artefacts Sarbolandi, Lefloch & Kolb describe ("Kinect range sensing: structured-light
versus time-of-flight Kinect", CVIU 139, 2015):

* flying pixels: a pixel whose footprint straddles a depth edge (its 3 x 3 neighbourhood spans more
  than :data:`EDGE_JUMP` m) mixes the two depths, z = w z_own + (1 - w) z_other with w uniform in
  [0, 1] (z_other: the neighbour depth furthest from its own; a pixel over nothing keeps its own);
* multipath near concave corners: light that reaches a pixel over a second surface lengthens its
  path, modelled as a bias k (z - the mean depth of the 21 x 21 neighbourhood) where the pixel lies
  behind its neighbourhood (a concavity seen from the camera), k = :data:`MULTIPATH_GAIN`, at most
  :data:`MULTIPATH_MAX` m. The size of the bias is our choice (the sources measure centimetres in
  room corners; a head's concavities are shallower), stated so that it can be changed.

``d435``: active stereo (Intel RealSense D435, 640 x 480, fx = fy = 385 px, baseline 50 mm,
0.28-3 m). Grunnet-Jepsen, Sweetser & Woodfill, "Best-known methods for tuning Intel RealSense D400
depth cameras for best performance" (Intel white paper, 2018): the depth RMS error is
z^2 s / (f B) with a subpixel disparity error s = 0.08 px, so it grows with z^2. Modelled as
disparity noise of that size, spatially correlated over about a pixel (the matcher's window:
white noise smoothed by a Gaussian of 1 px, rescaled to 0.08 px). Holes at occlusions: a pixel
whose surface point the second imager (50 mm to the right of the depth imager, the reference)
cannot see is invalid, the band left of every foreground edge that D400 images show. Surfaces
steeper than 75 degrees are invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.head.camera import DepthFrame, DepthIntrinsics, cast_rays, pixel_rays

FloatArray = NDArray[np.float64]

KINECT_V1 = DepthIntrinsics()
KINECT_V2 = DepthIntrinsics(
    width=512,
    height=424,
    fx=365.0,
    fy=365.0,
    cx=255.5,
    cy=211.5,
    baseline=0.0,
    disparity_step=0.0,
    min_depth=0.5,
    max_depth=4.5,
)
D435 = DepthIntrinsics(
    width=640,
    height=480,
    fx=385.0,
    fy=385.0,
    cx=319.5,
    cy=239.5,
    baseline=0.05,
    disparity_step=0.0,
    min_depth=0.28,
    max_depth=3.0,
)
#: Depth difference (m) within a 3 x 3 neighbourhood above which a time-of-flight pixel is an edge pixel.
EDGE_JUMP = 0.02
#: Multipath bias per metre of concavity, and its cap (m).
MULTIPATH_GAIN = 0.5
MULTIPATH_MAX = 0.01
#: The D435's subpixel disparity error (px).
D435_SUBPIXEL = 0.08


@dataclass(frozen=True)
class Sensor:
    """A depth sensor: its name, intrinsics and the steepest surface it still measures."""

    name: str
    intrinsics: DepthIntrinsics
    max_incidence_deg: float
    kind: str


SENSORS = {
    "kinect1": Sensor("kinect1", KINECT_V1, 80.0, "structured light (Kinect v1)"),
    "kinect2": Sensor("kinect2", KINECT_V2, 80.0, "time of flight (Kinect v2)"),
    "d435": Sensor("d435", D435, 75.0, "active stereo (RealSense D435)"),
}


def get_sensor(name: str) -> Sensor:
    """The sensor called ``name`` (kinect1, kinect2, d435)."""
    if name not in SENSORS:
        raise KnitcapError(f"sensor must be one of {', '.join(SENSORS)}, got {name!r}")
    return SENSORS[name]


# ---------------------------------------------------------------------------------------- kinect1
def axial_sigma(z: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Kinect v1 axial noise sigma_z in metres at depth ``z`` (m) and incidence angle ``theta``
    (rad), after Nguyen, Izadi & Lovell (2012), including their steep-angle term."""
    z = np.asarray(z, float)
    th = np.clip(np.asarray(theta, float), 0.0, math.pi / 2 - 1e-3)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2 + 0.0001 / np.sqrt(z) * th**2 / (math.pi / 2 - th) ** 2


def lateral_sigma_px(theta: ArrayLike) -> FloatArray:
    """Kinect v1 lateral noise sigma_L in pixels at incidence angle ``theta`` (rad), after Nguyen et al."""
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


# ---------------------------------------------------------------------------------------- kinect2
def tof_axial_sigma(z: ArrayLike, theta: ArrayLike) -> FloatArray:
    """Kinect v2 axial noise in metres after Fankhauser et al. (2015)."""
    z = np.asarray(z, float)
    th = np.clip(np.asarray(theta, float), 0.0, math.pi / 2 - 1e-3)
    mm = 1.5 - 0.5 * z + 0.3 * z**2 + 0.1 * z**1.5 * th**2 / (math.pi / 2 - th) ** 2
    return 0.001 * mm


def flying_pixels(z: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Mix the depths of pixels on depth edges (see the module docstring); z is (H, W), NaN = none."""
    from numpy.lib.stride_tricks import sliding_window_view

    pad = np.pad(z, 1, constant_values=np.nan)
    win = sliding_window_view(pad, (3, 3)).reshape(*z.shape, 9)
    with np.errstate(invalid="ignore"):
        far = np.nanmax(np.where(np.isfinite(win), win, -np.inf), axis=-1)
        near = np.nanmin(np.where(np.isfinite(win), win, np.inf), axis=-1)
    edge = np.isfinite(z) & np.isfinite(far) & np.isfinite(near) & ((far - near) > EDGE_JUMP)
    other = np.where(np.abs(far - z) > np.abs(near - z), far, near)
    w = rng.uniform(0.0, 1.0, z.shape)
    return np.where(edge, w * z + (1.0 - w) * other, z)


def multipath_bias(z: FloatArray, window: int = 21) -> FloatArray:
    """The multipath bias (m, >= 0) of each pixel from the concavity of its neighbourhood."""
    from scipy.ndimage import uniform_filter

    ok = np.isfinite(z)
    zf = np.where(ok, z, 0.0)
    s = uniform_filter(zf, window, mode="constant")
    n = uniform_filter(ok.astype(float), window, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0.5, s / np.maximum(n, 1e-12), np.nan)
    concave = np.where(ok & np.isfinite(mean), z - mean, 0.0)
    return np.clip(MULTIPATH_GAIN * concave, 0.0, MULTIPATH_MAX)


# ---------------------------------------------------------------------------------------- d435
def stereo_rms(
    z: ArrayLike, intrinsics: DepthIntrinsics = D435, subpixel: float = D435_SUBPIXEL
) -> FloatArray:
    """The depth RMS error z^2 s / (f B) of an active-stereo camera (Grunnet-Jepsen et al.), metres."""
    z = np.asarray(z, float)
    return z**2 * subpixel / (intrinsics.fx * intrinsics.baseline)


def correlated_noise(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float = 1.0) -> FloatArray:
    """Unit-variance Gaussian noise correlated over ``sigma_px`` pixels."""
    from scipy.ndimage import gaussian_filter

    white = rng.normal(0.0, 1.0, shape)
    smooth = gaussian_filter(white, sigma_px, mode="reflect")
    # a Gaussian kernel of sigma s in 2-D keeps 1 / (4 pi s^2) of the variance
    return smooth * math.sqrt(4.0 * math.pi * sigma_px**2)


# ---------------------------------------------------------------------------------------- render
def render_depth(
    mesh: Any,
    camera2world: ArrayLike,
    *,
    mesh2world: ArrayLike | None = None,
    sensor: str = "kinect1",
    intrinsics: DepthIntrinsics | None = None,
    noise: bool = True,
    quantize: bool = True,
    max_incidence_deg: float | None = None,
    rng: np.random.Generator | int | None = 0,
) -> DepthFrame:
    """Render ``mesh`` (a ``trimesh.Trimesh`` in its own frame, placed by ``mesh2world``) with the
    depth ``sensor`` at ``camera2world`` (see the module docstring); ``intrinsics`` and
    ``max_incidence_deg`` override the sensor's. ``noise=False`` gives the true depths (``quantize``
    only matters to the Kinect v1). Returns the organised cloud in the world frame."""
    import trimesh

    model = get_sensor(sensor)
    intr = model.intrinsics if intrinsics is None else intrinsics
    max_inc = math.radians(model.max_incidence_deg if max_incidence_deg is None else max_incidence_deg)
    rng = np.random.default_rng(rng)
    cam = np.asarray(camera2world, float)
    m2w = np.eye(4) if mesh2world is None else np.asarray(mesh2world, float)
    if cam.shape != (4, 4) or m2w.shape != (4, 4):
        raise KnitcapError("camera2world and mesh2world must be 4 x 4 matrices")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise KnitcapError("render_depth needs a non-empty triangle mesh")
    # Cast in the mesh's own frame (so that its cached Embree scene is reused across frames) and
    # bring the hits to the camera frame.
    cam2mesh = np.linalg.inv(m2w) @ cam
    rot, org = cam2mesh[:3, :3], cam2mesh[:3, 3]

    def cast(
        origin_cam: FloatArray, dirs_cam: FloatArray
    ) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
        h, p_m, n_m = cast_rays(mesh, rot @ origin_cam + org, dirs_cam @ rot.T)
        return h, (p_m - org) @ rot, n_m @ rot

    shape = (intr.height, intr.width)
    rays = pixel_rays(intr)
    dirs = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    hit, pts, nrm = cast(np.zeros(3), dirs)
    theta = np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", dirs, nrm)), 0.0, 1.0))
    if noise and sensor == "kinect1":
        # lateral noise: each pixel samples the surface at a randomly displaced image position
        sig_l = np.where(hit, lateral_sigma_px(theta), 0.8)
        du = (rng.normal(0.0, 1.0, hit.size) * sig_l).reshape(shape)
        dv = (rng.normal(0.0, 1.0, hit.size) * sig_l).reshape(shape)
        rays_j = pixel_rays(intr, du, dv)
        dirs_j = rays_j / np.linalg.norm(rays_j, axis=1, keepdims=True)
        hit, pts, nrm = cast(np.zeros(3), dirs_j)
        theta = np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", dirs_j, nrm)), 0.0, 1.0))
    z = np.where(hit, pts[:, 2], np.nan)
    bad = ~hit | (theta > max_inc)
    if noise:
        zz = np.where(hit, z, 1.0)
        if sensor == "kinect1":
            z = z + rng.normal(0.0, 1.0, z.size) * np.where(hit, axial_sigma(zz, theta), 0.0)
        elif sensor == "kinect2":
            z2 = np.where(bad, np.nan, z).reshape(shape)
            z2 = z2 + multipath_bias(z2)
            z2 = flying_pixels(z2, rng)
            z = z2.ravel() + rng.normal(0.0, 1.0, z.size) * np.where(hit, tof_axial_sigma(zz, theta), 0.0)
        else:  # d435: disparity noise, and the second imager's occlusions
            fb = intr.fx * intr.baseline
            disp = fb / zz + D435_SUBPIXEL * correlated_noise(shape, rng).ravel()
            z = np.where(hit & (disp > 0), fb / np.where(disp > 0, disp, 1.0), np.nan)
            bad |= ~_seen_by_second_imager(cast, pts, hit, intr.baseline)
    if quantize and noise and sensor == "kinect1":
        z = quantize_depth(z, intr)
    bad |= ~(z >= intr.min_depth) | ~(z <= intr.max_depth)
    z = np.where(bad, np.nan, z)
    local = rays * z[:, None]  # back-projected through the pixel centres, where the sensor reports it
    world = local @ cam[:3, :3].T + cam[:3, 3]
    return DepthFrame(
        points=world.reshape(*shape, 3),
        depth=z.reshape(shape),
        camera2world=cam,
        mesh2world=m2w,
        intrinsics=intr,
    )


def _seen_by_second_imager(
    cast: Any, pts: FloatArray, hit: NDArray[np.bool_], baseline: float
) -> NDArray[np.bool_]:
    """True where the point a pixel sees is also visible from the imager ``baseline`` m along +x."""
    seen = np.zeros(len(pts), bool)
    idx = np.flatnonzero(hit)
    if len(idx) == 0:
        return seen
    origin = np.array([baseline, 0.0, 0.0])
    d = pts[idx] - origin
    dist = np.linalg.norm(d, axis=1)
    h2, p2, _ = cast(origin, d / dist[:, None])
    first = np.where(h2, np.linalg.norm(np.nan_to_num(p2) - origin, axis=1), np.inf)
    seen[idx] = first >= dist - 0.002
    return seen
