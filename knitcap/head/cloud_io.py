"""Clouds for the head pipeline (paper §III): every input kind to one :class:`PointCloud`.

Inputs (:func:`read_frames`): cloud files (PLY through plyfile, PCD through pypcd4 including
binary_compressed, NPY / NPZ, XYZ text; :mod:`knitcap.head.formats`), ROS bags with a
``sensor_msgs/PointCloud2`` topic (:mod:`knitcap.head.rosbag`) and 16-bit depth PNGs with a
CameraInfo JSON (:mod:`knitcap.head.depth_image`). Several frames are fused
(:mod:`knitcap.head.fusion`). Points with a NaN or infinite coordinate, and points at exactly
(0, 0, 0) (how many sensors mark "no return"), are invalid and dropped.

Units and frames: the library works in metres. ``units="mm"`` divides a cloud file by 1000; a
cloud read as metres whose spread exceeds :data:`MM_SPREAD` (m) looks like millimetres and gets a
warning. ``extrinsics`` (a :class:`~knitcap.head.frames.Transform`, camera to robot base) maps the
cloud into the base frame first. The pipeline wants +z up: ``up`` names the cloud's up axis
(``"z"``, ``"-y"``, ``"0,1,0"``, ...; default +z, as in a robot's base frame, REP 103), and the
cloud is rotated by :func:`up_rotation` so that it becomes +z (``PointCloud.cloud2fit`` keeps that
rotation to map results back). The viewpoint (the camera position) comes from the caller, else from
the input (PCD ``VIEWPOINT``, a PLY comment ``viewpoint X Y Z``, an NPZ array ``viewpoint``, the
origin of a bag's or a depth image's camera frame), else the origin.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.head.formats import RawFrame, read_cloud_file, write_cloud_file, write_pcd, write_ply
from knitcap.head.frames import Transform
from knitcap.head.fusion import fuse_frames

FloatArray = NDArray[np.float64]

#: A cloud whose robust spread (95th percentile distance from the median point) exceeds this many
#: "metres" is most likely in millimetres.
MM_SPREAD = 20.0


@dataclass(frozen=True)
class PointCloud:
    """Valid points (n x 3, metres) in the fitting frame (+z up), the viewpoint in the same frame
    (``viewpoint_known`` False when neither the caller nor the file gave one and it is the origin),
    and ``cloud2fit``, the rotation from the cloud's frame (``frame_id``: the input's, or the
    extrinsics' parent frame when ``camera2base`` was applied) to the fitting frame."""

    points: FloatArray
    viewpoint: FloatArray
    cloud2fit: FloatArray = field(default_factory=lambda: np.eye(3))
    source: str = ""
    n_read: int = 0
    warnings: tuple[str, ...] = ()
    viewpoint_known: bool = True
    frame_id: str | None = None
    n_frames: int = 1
    camera2base: Transform | None = None
    #: For an organised cloud (one camera's H x W image): each point's flat pixel index and the
    #: image's (H, W), so that pixels without a reading can be used (:mod:`knitcap.head.no_return`).
    pixels: NDArray[np.int64] | None = None
    image_shape: tuple[int, int] | None = None

    def __len__(self) -> int:
        return len(self.points)


# ---------------------------------------------------------------------------------------- frames
def parse_vector(text: str, n: int, name: str) -> FloatArray:
    """Parse ``"x,y,z"`` (``n`` comma-separated numbers) for an option called ``name``."""
    try:
        vals = [float(t) for t in text.replace(" ", "").split(",") if t != ""]
    except ValueError:
        raise KnitcapError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(np.isfinite(vals)):
        raise KnitcapError(f"{name} must be {n} comma-separated finite numbers, got {text!r}")
    return np.asarray(vals, float)


def parse_up(up: str | ArrayLike) -> FloatArray:
    """The up direction from ``"x"``, ``"-y"``, ``"+z"`` or ``"ux,uy,uz"`` (normalised)."""
    if isinstance(up, str):
        key = up.strip().lower()
        axes = {"x": (1.0, 0, 0), "y": (0, 1.0, 0), "z": (0, 0, 1.0)}
        m = re.fullmatch(r"([+-]?)([xyz])", key)
        if m:
            vec = np.asarray(axes[m.group(2)], float) * (-1.0 if m.group(1) == "-" else 1.0)
        else:
            vec = parse_vector(key, 3, "up")
    else:
        vec = np.asarray(up, float).reshape(-1)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
        raise KnitcapError(f"up must be x, y, z, -x, -y, -z or a non-zero vector, got {up!r}")
    return vec / np.linalg.norm(vec)


def up_rotation(up: str | ArrayLike) -> FloatArray:
    """A rotation (3 x 3) taking the unit vector ``up`` to +z: the smallest one when ``up`` has a
    non-negative z component, else a half turn about x followed by the smallest one."""
    a = parse_up(up)
    b = np.array([0.0, 0.0, 1.0])
    # Rodrigues' formula I + [v]x + [v]x^2 / (1 + c) is exact and stable for c = a.b >= 0; for a
    # vector pointing downwards, first turn it half about x (then c > 0), so no case is unstable.
    pre = np.eye(3)
    if float(a @ b) < 0:
        pre = np.diag([1.0, -1.0, -1.0])
        a = pre @ a
    v = np.cross(a, b)
    c = float(a @ b)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return (np.eye(3) + vx + vx @ vx / (1 + c)) @ pre


# ---------------------------------------------------------------------------------------- readers
def read_frames(
    path: str | os.PathLike[str],
    *,
    topic: str | None = None,
    frames: slice | None = None,
    camera_info: str | os.PathLike[str] | None = None,
) -> list[RawFrame]:
    """The frames one input holds: a ROS bag gives the PointCloud2 messages ``frames`` of ``topic``
    (:mod:`knitcap.head.rosbag`), a ``.png`` the depth image with its CameraInfo
    (:mod:`knitcap.head.depth_image`), any other file one cloud (:mod:`knitcap.head.formats`)."""
    from knitcap.head.rosbag import is_bag, read_bag_frames

    p = Path(path)
    if is_bag(p):
        return read_bag_frames(p, topic, frames if frames is not None else slice(0, 1))
    if topic is not None or (frames is not None and frames != slice(0, 1)):
        raise KnitcapError(f"{p}: --topic, --frame and --frames are for ROS bags (.bag, .db3, .mcap)")
    if p.suffix.lower() == ".png":
        from knitcap.head.depth_image import read_depth_png

        return [read_depth_png(p, camera_info)]
    if camera_info is not None:
        raise KnitcapError(f"{p}: --camera-info is for depth images (.png)")
    return [read_cloud_file(p)]


def read_points(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray | None]:
    """All points of a cloud file as stored (n x 3, invalid ones included) and the viewpoint it
    carries (or None). The format comes from the suffix; a one-line error on any problem."""
    raw = read_cloud_file(path)
    return raw.points.reshape(-1, 3), raw.viewpoint


def valid_mask(points: ArrayLike) -> NDArray[np.bool_]:
    """True for points with finite coordinates that are not exactly (0, 0, 0)."""
    p = np.asarray(points, float)
    return np.all(np.isfinite(p), axis=1) & np.any(p != 0.0, axis=1)


def looks_like_millimetres(points: ArrayLike) -> bool:
    """True when the cloud's robust spread (95th percentile distance from the median point)
    exceeds :data:`MM_SPREAD` metres: a tabletop scene in metres is a few metres at most."""
    p = np.asarray(points, float)
    if len(p) == 0:
        return False
    spread = np.percentile(np.linalg.norm(p - np.median(p, axis=0), axis=1), 95)
    return bool(spread > MM_SPREAD)


def load_cloud(
    path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    units: str = "m",
    up: str | ArrayLike | None = None,
    viewpoint: ArrayLike | None = None,
    topic: str | None = None,
    frames: slice | None = None,
    camera_info: str | os.PathLike[str] | None = None,
    extrinsics: Transform | None = None,
    frame_id: str | None = None,
) -> PointCloud:
    """Read a cloud for the head pipeline from one input or several (fused, see
    :mod:`knitcap.head.fusion`): convert to metres, map it with ``extrinsics`` (child to parent
    frame) where given, drop invalid points, rotate so that ``up`` becomes +z (default: +z, the up
    axis of a robot's base frame; an optical frame has none and needs ``extrinsics`` or ``up``).
    ``viewpoint`` is given in the file's frame and units (default: the file's, else the origin).
    ``frame_id`` names the input's frame where the file does not. Raises :class:`KnitcapError`
    for an empty or all-invalid cloud."""
    if units not in ("m", "mm"):
        raise KnitcapError(f"units must be 'm' or 'mm', got {units!r}")
    paths = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    if not paths:
        raise KnitcapError("no input cloud given")
    raws: list[RawFrame] = []
    metric = False  # a bag or a depth image is in metres by definition
    for p in paths:
        got = read_frames(p, topic=topic, frames=frames, camera_info=camera_info)
        metric |= Path(p).suffix.lower() == ".png" or got[0].frame_id is not None
        raws += got
    if metric and units != "m":
        raise KnitcapError(
            "--units is for cloud files: ROS bags are in metres and depth PNGs in millimetres by definition"
        )
    names = {r.frame_id for r in raws if r.frame_id is not None}
    if len(names) > 1:
        raise KnitcapError(
            f"the frames are in different frames ({', '.join(sorted(names))}); give one camera's frames"
        )
    src_frame = frame_id if frame_id is not None else (names.pop() if names else None)
    source = str(paths[0]) if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} more)"
    if len(raws) > 1:
        source += f" ({len(raws)} frames fused)"
    pts = fuse_frames([r.points for r in raws])
    vp_file = next((r.viewpoint for r in raws if r.viewpoint is not None), None)
    vp = vp_file if viewpoint is None else viewpoint
    scale = 0.001 if units == "mm" else 1.0
    if extrinsics is not None:
        if src_frame is not None and src_frame != extrinsics.child:
            raise KnitcapError(
                f"the extrinsics map {extrinsics.child} to {extrinsics.parent}, "
                f"but the cloud is in {src_frame}"
            )
        pts = extrinsics.apply(np.asarray(pts, float) * scale)
        vp = extrinsics.apply((np.zeros(3) if vp is None else np.asarray(vp, float).reshape(-1)) * scale)
        scale, units, src_frame = 1.0, "m", extrinsics.parent
        vp_known = True
    else:
        vp_known = vp is not None
        if up is None and src_frame is not None and "optical" in src_frame:
            raise KnitcapError(
                f"{source} is in the camera's optical frame {src_frame} (z forward, y down), "
                "where no axis is up: "
                "give --extrinsics CAM2BASE.json (or --up with the up direction in that frame)"
            )
    cloud = cloud_from_points(pts, units=units, up="z" if up is None else up, viewpoint=vp, source=source)
    return replace(
        cloud,
        viewpoint_known=vp_known,
        frame_id=src_frame,
        n_frames=len(raws),
        camera2base=extrinsics,
    )


def cloud_from_points(
    points: ArrayLike,
    *,
    units: str = "m",
    up: str | ArrayLike = "z",
    viewpoint: ArrayLike | None = None,
    source: str = "cloud",
) -> PointCloud:
    """A :class:`PointCloud` from an array (n x 3 or H x W x 3) with the rules of :func:`load_cloud`."""
    if units not in ("m", "mm"):
        raise KnitcapError(f"units must be 'm' or 'mm', got {units!r}")
    raw = np.asarray(points, float)
    image_shape = None
    if raw.ndim == 3 and raw.shape[-1] == 3:
        image_shape = (int(raw.shape[0]), int(raw.shape[1]))
        raw = raw.reshape(-1, 3)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise KnitcapError(f"{source}: points must be n x 3 or H x W x 3, got shape {raw.shape}")
    if len(raw) == 0:
        raise KnitcapError(f"{source}: the cloud has no points")
    ok = valid_mask(raw)
    if not np.any(ok):
        raise KnitcapError(f"{source}: all {len(raw)} points are invalid (NaN, infinite or zero)")
    pts = raw[ok]
    scale = 0.001 if units == "mm" else 1.0
    warnings: list[str] = []
    if units == "m" and looks_like_millimetres(pts):
        warnings.append(
            f"{source}: the cloud spans thousands of metres, it looks like millimetres (use --units mm)"
        )
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, float).reshape(-1)
    if vp.shape != (3,) or not np.all(np.isfinite(vp)):
        raise KnitcapError(f"{source}: the viewpoint must be three finite numbers")
    rot = up_rotation(up)
    return PointCloud(
        points=(pts * scale) @ rot.T,
        viewpoint=(vp * scale) @ rot.T,
        cloud2fit=rot,
        source=source,
        n_read=len(raw),
        warnings=tuple(warnings),
        viewpoint_known=viewpoint is not None,
        pixels=None if image_shape is None else np.flatnonzero(ok),
        image_shape=image_shape,
    )


# ---------------------------------------------------------------------------------------- writers
def write_cloud(
    path: str | os.PathLike[str], points: ArrayLike, *, viewpoint: ArrayLike | None = None
) -> None:
    """Write a cloud in the format its suffix names (.ply, .pcd, .npy, .npz, .xyz); see
    :func:`knitcap.head.formats.write_cloud_file`."""
    write_cloud_file(path, points, viewpoint=viewpoint)


__all__ = [
    "MM_SPREAD",
    "PointCloud",
    "cloud_from_points",
    "load_cloud",
    "looks_like_millimetres",
    "parse_up",
    "parse_vector",
    "read_frames",
    "read_points",
    "up_rotation",
    "valid_mask",
    "write_cloud",
    "write_pcd",
    "write_ply",
]
