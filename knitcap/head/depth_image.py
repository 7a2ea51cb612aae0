"""Depth images: a 16-bit PNG in millimetres with its intrinsics in a JSON ``sensor_msgs/CameraInfo``.

The depth image is what ROS depth drivers publish (REP 118: ``16UC1``, millimetres, 0 = no
reading) saved as PNG. The CameraInfo JSON is the message's fields, in the ROS 1 spelling (``K``,
``D``, ``distortion_model``, ``width``, ``height``, ``header.frame_id``) or the ROS 2 one (``k``,
``d``, ...). The image is back-projected through K into an organised cloud (H x W x 3, metres) in
the camera's optical frame (x right, y down, z forward), seen from its origin; ``plumb_bob`` and
``rational_polynomial`` distortion are undone by the fixed-point iteration OpenCV uses. Without
``--camera-info``, ``DEPTH.png.camera_info.json`` beside the image is used.

:func:`write_depth_png` and :func:`write_camera_info` write the same two files
(``render-depth --out d.png`` does).
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import read_json, write_bytes_atomic, write_json_atomic
from knitcap.head.formats import RawFrame

FloatArray = NDArray[np.float64]
DEPTH_SCALE = 0.001
"""Metres per depth unit of a 16-bit depth PNG (REP 118: millimetres)."""


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics as ``sensor_msgs/CameraInfo`` gives them."""

    width: int
    height: int
    k: FloatArray
    d: FloatArray
    distortion_model: str = "plumb_bob"
    frame_id: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ROS 2 spelling of the message (lower-case fields)."""
        return {
            "header": {"frame_id": self.frame_id or ""},
            "height": self.height,
            "width": self.width,
            "distortion_model": self.distortion_model,
            "d": self.d.tolist(),
            "k": self.k.reshape(-1).tolist(),
            "r": np.eye(3).reshape(-1).tolist(),
            "p": np.hstack([self.k, np.zeros((3, 1))]).reshape(-1).tolist(),
        }


def camera_info_path(depth_path: str | os.PathLike[str]) -> Path:
    """The default CameraInfo beside a depth image: ``DEPTH.png.camera_info.json``."""
    p = Path(depth_path)
    return p.with_name(p.name + ".camera_info.json")


def camera_info_from_dict(data: Any, source: str = "camera info") -> CameraInfo:
    """Parse a CameraInfo document (ROS 1 or ROS 2 spelling)."""
    if not isinstance(data, dict):
        raise KnitcapError(f"{source}: a CameraInfo JSON object was expected")

    def get(*names: str) -> Any:
        for n in names:
            if n in data:
                return data[n]
        return None

    try:
        width, height = int(get("width")), int(get("height"))
        k = np.asarray(get("k", "K"), float).reshape(3, 3)
        d_raw = get("d", "D")
        d = np.zeros(0) if d_raw is None else np.asarray(d_raw, float).reshape(-1)
    except (TypeError, ValueError):
        raise KnitcapError(f"{source}: CameraInfo needs width, height and a 3 x 3 K (k) of numbers") from None
    model = str(get("distortion_model") or "plumb_bob")
    header = data.get("header") if isinstance(data.get("header"), dict) else {}
    frame = str(header.get("frame_id", "")) or None
    if not (0 < width <= 10000 and 0 < height <= 10000):
        raise KnitcapError(f"{source}: image size {width} x {height} is not in [1, 10000]")
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
        raise KnitcapError(f"{source}: K and D must be finite numbers")
    if not (k[0, 0] > 0 and k[1, 1] > 0 and k[2, 2] == 1 and k[1, 0] == 0 and np.all(k[2, :2] == 0)):
        raise KnitcapError(f"{source}: K must be [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0, got {k.tolist()}")
    if np.any(d != 0) and model not in ("plumb_bob", "rational_polynomial"):
        raise KnitcapError(
            f"{source}: distortion model {model!r} is not supported (plumb_bob, rational_polynomial)"
        )
    return CameraInfo(width, height, k, d, model, frame)


def read_camera_info(path: str | os.PathLike[str]) -> CameraInfo:
    """Read a CameraInfo JSON file; any problem is one line."""
    data = read_json(path, what="camera info", hint=" (give --camera-info FILE.json)")
    return camera_info_from_dict(data, str(Path(path)))


def undistort_normalised(
    x: FloatArray, y: FloatArray, d: FloatArray, iterations: int = 10
) -> tuple[FloatArray, FloatArray]:
    """Undo plumb_bob / rational_polynomial distortion (k1 k2 p1 p2 k3 [k4 k5 k6]) of normalised
    image coordinates by fixed-point iteration (as OpenCV's undistortPoints)."""
    c = np.zeros(8)
    c[: min(8, len(d))] = d[:8]
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    xu, yu = x.copy(), y.copy()
    for _ in range(iterations):
        r2 = xu * xu + yu * yu
        radial = (1 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1 + ((k6 * r2 + k5) * r2 + k4) * r2)
        dx = 2 * p1 * xu * yu + p2 * (r2 + 2 * xu * xu)
        dy = p1 * (r2 + 2 * yu * yu) + 2 * p2 * xu * yu
        xu = (x - dx) / radial
        yu = (y - dy) / radial
    return xu, yu


def depth_to_points(depth_m: ArrayLike, info: CameraInfo) -> FloatArray:
    """Back-project a depth image (H x W, metres, NaN or 0 = none) to an organised cloud (H, W, 3)
    in the optical frame."""
    z = np.asarray(depth_m, float)
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w].astype(float)
    k = info.k
    x = (u - k[0, 2] - k[0, 1] * (v - k[1, 2]) / k[1, 1]) / k[0, 0]
    y = (v - k[1, 2]) / k[1, 1]
    if info.d.size and np.any(info.d != 0):
        x, y = undistort_normalised(x, y, info.d)
    z = np.where(z > 0, z, np.nan)
    return np.stack([x * z, y * z, z], axis=-1)


def read_depth_png(
    path: str | os.PathLike[str], camera_info: str | os.PathLike[str] | None = None
) -> RawFrame:
    """A 16-bit depth PNG (millimetres) and its CameraInfo to an organised :class:`RawFrame` in the
    camera's optical frame (viewpoint: its origin; frame: the CameraInfo's ``header.frame_id``)."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.exists():
        raise KnitcapError(f"depth image not found: {p}")
    info = read_camera_info(camera_info if camera_info is not None else camera_info_path(p))
    try:
        with Image.open(p) as im:
            mode = im.mode
            arr = np.asarray(im)
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise KnitcapError(
            f"{p}: not a readable PNG ({str(exc).splitlines()[0] if str(exc) else exc})"
        ) from None
    if mode not in ("I;16", "I;16B", "I;16L", "I") or arr.ndim != 2:
        raise KnitcapError(
            f"{p}: a depth image must be a one-channel 16-bit PNG in millimetres, this one is mode {mode!r}"
        )
    if arr.shape != (info.height, info.width):
        raise KnitcapError(
            f"{p}: the image is {arr.shape[1]} x {arr.shape[0]} but the camera info says "
            f"{info.width} x {info.height}"
        )
    if np.any(arr < 0) or np.any(arr > 65535):
        raise KnitcapError(f"{p}: depth values outside 0..65535")
    return RawFrame(depth_to_points(arr.astype(float) * DEPTH_SCALE, info), np.zeros(3), info.frame_id)


def write_depth_png(path: str | os.PathLike[str], depth_m: ArrayLike) -> None:
    """Write a depth image (metres, NaN = none) as a 16-bit PNG in millimetres (0 = none), atomically."""
    from PIL import Image

    z = np.asarray(depth_m, float)
    mm = np.where(np.isfinite(z) & (z > 0), np.round(z / DEPTH_SCALE), 0.0)
    if np.any(mm > 65535):
        raise KnitcapError(
            f"depth beyond {65535 * DEPTH_SCALE:.3f} m does not fit a 16-bit PNG in millimetres"
        )
    buf = io.BytesIO()
    Image.fromarray(mm.astype(np.uint16)).save(buf, format="PNG")
    write_bytes_atomic(buf.getvalue(), path)


def write_camera_info(path: str | os.PathLike[str], info: CameraInfo) -> None:
    """Write a CameraInfo JSON (ROS 2 spelling)."""
    write_json_atomic(info.to_dict(), path)


def camera_info_of(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, frame_id: str
) -> CameraInfo:
    """A distortion-free CameraInfo."""
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)):
        raise KnitcapError("intrinsics must be finite")
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraInfo(int(width), int(height), k, np.zeros(5), "plumb_bob", frame_id)
