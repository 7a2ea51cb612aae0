"""Named rigid transforms between frames: the camera-to-robot-base extrinsics (``--extrinsics``).

A transform is named after what it maps, as pytransform3d and ROS tf do: ``camera2base`` takes
points in the child frame (the camera's, e.g. ``camera_depth_optical_frame``) to the parent frame
(the robot's, e.g. ``base_link``): p_parent = R p_child + t. A ``CAM2BASE.json`` is one of

* ``{"parent_frame": "base_link", "child_frame": "camera_link", "matrix": [[...4 x 4...]]}``
* ``{"parent_frame": ..., "child_frame": ..., "translation": [x, y, z],
  "quaternion_xyzw": [x, y, z, w]}`` (``"rotation"`` may stand for ``"quaternion_xyzw"``)
* a ROS ``geometry_msgs/TransformStamped`` as JSON: ``{"header": {"frame_id": parent},
  "child_frame_id": child, "transform": {"translation": {"x", "y", "z"}, "rotation":
  {"x", "y", "z", "w"}}}`` (what ``tf2_echo`` or a hand-eye calibration gives).

Lengths are metres unless the file says ``"units": "mm"``. The rotation must be orthonormal and
right-handed (to 1e-6), a quaternion of unit norm (to 1e-3; it is then normalised); a camera
more than :data:`MAX_TRANSLATION` m from the base is refused as a units mistake.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from knitcap.errors import KnitcapError
from knitcap.fileio import read_json, write_json_atomic

FloatArray = NDArray[np.float64]
MAX_TRANSLATION = 50.0
"""Metres: no camera of this set-up is further from the robot's base."""
_FRAME_RE = re.compile(r"^[A-Za-z0-9_/.\-]{1,200}$")


def check_frame_id(name: Any, what: str = "frame name") -> str:
    """A tf frame name: 1-200 characters of letters, digits, ``_ / . -`` (no spaces)."""
    if not isinstance(name, str) or not _FRAME_RE.match(name):
        raise KnitcapError(f"{what} must be 1-200 letters, digits or _ / . - (no spaces), got {name!r}")
    return name


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``child2parent`` (4 x 4) between two named frames."""

    matrix: FloatArray
    parent: str
    child: str

    @property
    def rotation(self) -> FloatArray:
        return self.matrix[:3, :3]

    @property
    def translation(self) -> FloatArray:
        return self.matrix[:3, 3]

    def apply(self, points: ArrayLike) -> FloatArray:
        """Points (..., 3) in the child frame to the parent frame (NaN stays NaN)."""
        p = np.asarray(points, float)
        return p @ self.rotation.T + self.translation

    def to_dict(self) -> dict[str, Any]:
        return {
            "parent_frame": self.parent,
            "child_frame": self.child,
            "units": "m",
            "translation": self.translation.tolist(),
            "quaternion_xyzw": Rotation.from_matrix(self.rotation).as_quat().tolist(),
            "matrix": self.matrix.tolist(),
        }


def transform_from_dict(data: Any, source: str = "extrinsics") -> Transform:
    """Parse one of the forms in the module docstring."""
    if not isinstance(data, dict):
        raise KnitcapError(f"{source}: an extrinsics JSON object was expected")
    units = data.get("units", "m")
    if units not in ("m", "mm"):
        raise KnitcapError(f'{source}: units must be "m" or "mm", got {units!r}')
    scale = 0.001 if units == "mm" else 1.0
    if "transform" in data:  # geometry_msgs/TransformStamped
        header = data.get("header") if isinstance(data.get("header"), dict) else {}
        parent, child = header.get("frame_id"), data.get("child_frame_id")
        tf = data["transform"]
        try:
            t = np.array([float(tf["translation"][k]) for k in "xyz"])
            q = np.array([float(tf["rotation"][k]) for k in "xyzw"])
        except (KeyError, TypeError, ValueError):
            raise KnitcapError(
                f"{source}: transform needs translation {{x, y, z}} and rotation {{x, y, z, w}}"
            ) from None
        rot = _rotation_from_quaternion(q, source)
    else:
        parent, child = data.get("parent_frame"), data.get("child_frame")
        if "matrix" in data:
            try:
                m = np.asarray(data["matrix"], float)
            except (TypeError, ValueError):
                raise KnitcapError(f"{source}: matrix must be 4 x 4 numbers") from None
            if m.shape != (4, 4) or not np.all(np.isfinite(m)):
                raise KnitcapError(f"{source}: matrix must be 4 x 4 finite numbers, got shape {m.shape}")
            if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
                raise KnitcapError(f"{source}: the matrix's last row must be 0 0 0 1, got {m[3].tolist()}")
            rot, t = m[:3, :3], m[:3, 3]
            if not (np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) and np.linalg.det(rot) > 0):
                raise KnitcapError(f"{source}: the matrix's rotation is not orthonormal and right-handed")
        elif "translation" in data:
            q_raw = data.get("quaternion_xyzw", data.get("rotation"))
            try:
                t = np.asarray(data["translation"], float).reshape(3)
                q = np.asarray(q_raw, float).reshape(4)
            except (TypeError, ValueError):
                raise KnitcapError(
                    f"{source}: translation needs 3 numbers and quaternion_xyzw 4 (x, y, z, w)"
                ) from None
            rot = _rotation_from_quaternion(q, source)
        else:
            raise KnitcapError(f"{source}: give a 4 x 4 matrix, or translation and quaternion_xyzw")
    parent = check_frame_id(parent, f"{source}: the parent frame (parent_frame)")
    child = check_frame_id(child, f"{source}: the child frame (child_frame)")
    if parent == child:
        raise KnitcapError(f"{source}: the parent and child frames are both {parent!r}")
    t = np.asarray(t, float) * scale
    if not np.all(np.isfinite(t)):
        raise KnitcapError(f"{source}: the translation must be finite")
    if np.linalg.norm(t) > MAX_TRANSLATION:
        raise KnitcapError(
            f"{source}: the camera is {np.linalg.norm(t):.4g} m from {parent} "
            f"(more than {MAX_TRANSLATION:g} m): "
            'is the translation in millimetres? say "units": "mm"'
        )
    m = np.eye(4)
    m[:3, :3] = Rotation.from_matrix(rot).as_matrix()
    m[:3, 3] = t
    return Transform(m, parent, child)


def _rotation_from_quaternion(q: FloatArray, source: str) -> FloatArray:
    if not np.all(np.isfinite(q)):
        raise KnitcapError(f"{source}: the quaternion must be finite")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise KnitcapError(f"{source}: the quaternion (x, y, z, w) has norm {norm:.6g}, not 1")
    return Rotation.from_quat(q / norm).as_matrix()


def load_extrinsics(path: str | os.PathLike[str]) -> Transform:
    """Read a ``CAM2BASE.json`` (see the module docstring)."""
    data = read_json(path, what="extrinsics file")
    return transform_from_dict(data, str(Path(path)))


def save_extrinsics(transform: Transform, path: str | os.PathLike[str]) -> None:
    """Write a transform in the first two forms at once (matrix, translation and quaternion)."""
    write_json_atomic(transform.to_dict(), path)
