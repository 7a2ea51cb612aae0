"""Trajectory files that robot software reads: JSON, CSV, NPZ and ROS message dictionaries.

- ``json``: ``{"schema": "knitcap.trajectory/1", "frame_id": ..., "samples": [{"t", "theta", "phi",
  "left": {"position", "o", "p", "n", "quaternion_xyzw"}, "right": {...}}, ...]}`` plus metadata.
- ``csv``: one row a sample: ``t, theta, phi`` then per hand ``{hand}_x, _y, _z`` (position),
  ``{hand}_ox..oz, _px..pz, _nx..nz`` and ``{hand}_qx, _qy, _qz, _qw``; the frame in a ``#`` line.
- ``npz``: the same arrays by name (``left_position`` (n, 3), ...), plus ``frame_id``.
- ``ros``: JSON shaped like ``trajectory_msgs/MultiDOFJointTrajectory`` (joint names
  ``left_tool``/``right_tool``, one transform per hand and point, ``time_from_start``) and one
  ``geometry_msgs/PoseArray`` per arm, ready for roslibpy's ``roslibpy.Message(d)`` or rclpy's
  ``rosidl_runtime_py.set_message_fields``. ROS 2 durations are ``{"sec", "nanosec"}``, ROS 1
  ``{"secs", "nsecs"}`` (``ros_version``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.fileio import Format, write_bytes_atomic
from knitcap.policy.trajectory import SIDES, TRAJECTORY_SCHEMA, DualArmTrajectory, HandPath

FORMATS = ("json", "csv", "npz", "ros")
ROS_SCHEMA = "knitcap.trajectory.ros/1"
JOINT_NAMES = {"left": "left_tool", "right": "right_tool"}
_VEC = ("position", "o", "p", "n")


# --------------------------------------------------------------------------- JSON
def trajectory_to_dict(traj: DualArmTrajectory) -> dict[str, Any]:
    """The ``knitcap.trajectory/1`` document."""
    samples = []
    for i in range(traj.samples):
        entry: dict[str, Any] = {
            "t": float(traj.t[i]),
            "theta": float(traj.theta[i]),
            "phi": float(traj.phi[i]),
        }
        for name in SIDES:
            hand = traj.hand(name)
            entry[name] = {k: getattr(hand, k)[i].tolist() for k in (*_VEC, "quaternion_xyzw")}
        samples.append(entry)
    return {
        "schema": TRAJECTORY_SCHEMA,
        "frame_id": traj.frame_id,
        "delta": traj.delta,
        "controls": None if traj.controls is None else np.asarray(traj.controls).tolist(),
        "constraints": traj.constraints,
        "hand_frame": "columns o, p, n = x, y, z of the hand; left = head's -u side",
        "samples": samples,
    }


def trajectory_from_dict(data: Any, source: str = "trajectory") -> DualArmTrajectory:
    """Parse a ``knitcap.trajectory/1`` document."""
    if not isinstance(data, dict) or data.get("schema") != TRAJECTORY_SCHEMA:
        found = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise KnitcapError(f"{source}: schema is {found!r}, expected {TRAJECTORY_SCHEMA!r}")
    try:
        samples = data["samples"]
        arrays: dict[str, Any] = {k: np.array([s[k] for s in samples], float) for k in ("t", "theta", "phi")}
        hands = {
            name: HandPath(
                **{k: np.array([s[name][k] for s in samples], float) for k in (*_VEC, "quaternion_xyzw")}
            )
            for name in SIDES
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise KnitcapError(f"{source}: malformed trajectory sample ({exc})") from None
    controls = data.get("controls")
    return DualArmTrajectory(
        **arrays,
        left=hands["left"],
        right=hands["right"],
        frame_id=str(data.get("frame_id", "world")),
        delta=float(data.get("delta", 0.01)),
        controls=None if controls is None else np.asarray(controls, float),
        constraints=dict(data.get("constraints") or {}),
    )


# --------------------------------------------------------------------------- CSV
def _csv_columns() -> list[str]:
    cols = ["t", "theta", "phi"]
    for name in SIDES:
        cols += [f"{name}_{a}" for a in "xyz"]
        for vec in ("o", "p", "n"):
            cols += [f"{name}_{vec}{a}" for a in "xyz"]
        cols += [f"{name}_q{a}" for a in "xyzw"]
    return cols


def trajectory_to_csv(traj: DualArmTrajectory) -> str:
    buf = io.StringIO()
    buf.write(f"# schema={TRAJECTORY_SCHEMA} frame_id={traj.frame_id} delta={traj.delta!r}\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(_csv_columns())
    parts = [traj.t[:, None], traj.theta[:, None], traj.phi[:, None]]
    for name in SIDES:
        hand = traj.hand(name)
        parts += [hand.position, hand.o, hand.p, hand.n, hand.quaternion_xyzw]
    for row in np.hstack(parts):
        writer.writerow([repr(float(x)) for x in row])
    return buf.getvalue()


def trajectory_from_csv(text: str, source: str = "trajectory.csv") -> DualArmTrajectory:
    lines = text.splitlines()
    meta: dict[str, str] = {}
    if lines and lines[0].startswith("#"):
        for item in lines[0][1:].split():
            key, _, value = item.partition("=")
            meta[key] = value
        lines = lines[1:]
    if meta.get("schema") != TRAJECTORY_SCHEMA:
        raise KnitcapError(f"{source}: not a knitcap trajectory CSV (no '# schema={TRAJECTORY_SCHEMA}' line)")
    rows = list(csv.reader(lines))
    if not rows or rows[0] != _csv_columns():
        raise KnitcapError(f"{source}: unexpected CSV columns")
    try:
        data = np.array(rows[1:], dtype=float)
    except ValueError as exc:
        raise KnitcapError(f"{source}: non-numeric CSV value ({exc})") from None
    col = {c: i for i, c in enumerate(rows[0])}

    def block(names: list[str]) -> np.ndarray:
        return data[:, [col[c] for c in names]]

    hands = {}
    for name in SIDES:
        hands[name] = HandPath(
            position=block([f"{name}_{a}" for a in "xyz"]),
            o=block([f"{name}_o{a}" for a in "xyz"]),
            p=block([f"{name}_p{a}" for a in "xyz"]),
            n=block([f"{name}_n{a}" for a in "xyz"]),
            quaternion_xyzw=block([f"{name}_q{a}" for a in "xyzw"]),
        )
    return DualArmTrajectory(
        t=data[:, 0],
        theta=data[:, 1],
        phi=data[:, 2],
        left=hands["left"],
        right=hands["right"],
        frame_id=meta.get("frame_id", "world"),
        delta=float(meta.get("delta", 0.01)),
    )


# --------------------------------------------------------------------------- NPZ
def trajectory_to_npz_bytes(traj: DualArmTrajectory) -> bytes:
    arrays: dict[str, Any] = {
        "t": traj.t,
        "theta": traj.theta,
        "phi": traj.phi,
        "frame_id": np.array(traj.frame_id),
        "schema": np.array(TRAJECTORY_SCHEMA),
        "delta": np.array(traj.delta),
    }
    for name in SIDES:
        hand = traj.hand(name)
        for k in (*_VEC, "quaternion_xyzw"):
            arrays[f"{name}_{k}"] = getattr(hand, k)
    if traj.controls is not None:
        arrays["controls"] = np.asarray(traj.controls)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def trajectory_from_npz(path: str | os.PathLike[str]) -> DualArmTrajectory:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z.get("schema", "")) != TRAJECTORY_SCHEMA:
                raise KnitcapError(f"{path}: not a knitcap trajectory NPZ")
            hands = {
                name: HandPath(**{k: z[f"{name}_{k}"] for k in (*_VEC, "quaternion_xyzw")}) for name in SIDES
            }
            return DualArmTrajectory(
                t=z["t"],
                theta=z["theta"],
                phi=z["phi"],
                left=hands["left"],
                right=hands["right"],
                frame_id=str(z["frame_id"]),
                delta=float(z["delta"]),
                controls=z["controls"] if "controls" in z else None,
            )
    except (OSError, ValueError, KeyError) as exc:
        if isinstance(exc, KnitcapError):
            raise
        raise KnitcapError(f"{path}: cannot read trajectory NPZ ({exc})") from None


# --------------------------------------------------------------------------- ROS
def _duration(seconds: float, ros_version: int) -> dict[str, int]:
    sec = math.floor(seconds)
    nanos = round((seconds - sec) * 1e9)
    if nanos >= 1_000_000_000:
        sec, nanos = sec + 1, nanos - 1_000_000_000
    return {"sec": sec, "nanosec": nanos} if ros_version == 2 else {"secs": sec, "nsecs": nanos}


def _header(frame_id: str, ros_version: int) -> dict[str, Any]:
    stamp = {"sec": 0, "nanosec": 0} if ros_version == 2 else {"secs": 0, "nsecs": 0}
    header: dict[str, Any] = {"stamp": stamp, "frame_id": frame_id}
    if ros_version == 1:
        header["seq"] = 0
    return header


def _vec3(x: np.ndarray) -> dict[str, float]:
    return {"x": float(x[0]), "y": float(x[1]), "z": float(x[2])}


def _quat(q: np.ndarray) -> dict[str, float]:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def trajectory_to_ros(traj: DualArmTrajectory, ros_version: int = 2) -> dict[str, Any]:
    """``{"multi_dof_joint_trajectory": MultiDOFJointTrajectory, "pose_arrays": {"left": PoseArray,
    "right": PoseArray}}`` as plain dictionaries with ROS field names."""
    if ros_version not in (1, 2):
        raise KnitcapError(f"ros_version must be 1 or 2, got {ros_version}")
    points = []
    for i in range(traj.samples):
        transforms = [
            {
                "translation": _vec3(traj.hand(name).position[i]),
                "rotation": _quat(traj.hand(name).quaternion_xyzw[i]),
            }
            for name in SIDES
        ]
        points.append(
            {
                "transforms": transforms,
                "velocities": [],
                "accelerations": [],
                "time_from_start": _duration(float(traj.t[i]), ros_version),
            }
        )
    pose_arrays = {
        name: {
            "header": _header(traj.frame_id, ros_version),
            "poses": [
                {
                    "position": _vec3(traj.hand(name).position[i]),
                    "orientation": _quat(traj.hand(name).quaternion_xyzw[i]),
                }
                for i in range(traj.samples)
            ],
        }
        for name in SIDES
    }
    return {
        "schema": ROS_SCHEMA,
        "ros_version": ros_version,
        "multi_dof_joint_trajectory": {
            "header": _header(traj.frame_id, ros_version),
            "joint_names": [JOINT_NAMES[name] for name in SIDES],
            "points": points,
        },
        "pose_arrays": pose_arrays,
        "theta": traj.theta.tolist(),
        "phi": traj.phi.tolist(),
    }


def trajectory_from_ros(data: Any, source: str = "ros trajectory") -> DualArmTrajectory:
    """Rebuild a trajectory from :func:`trajectory_to_ros`'s dictionary (o, p, n from the quaternions)."""
    from scipy.spatial.transform import Rotation

    if not isinstance(data, dict) or data.get("schema") != ROS_SCHEMA:
        raise KnitcapError(f"{source}: not a knitcap ROS trajectory (schema {ROS_SCHEMA!r})")
    try:
        msg = data["multi_dof_joint_trajectory"]
        ver = int(data.get("ros_version", 2))
        sec_key, ns_key = ("sec", "nanosec") if ver == 2 else ("secs", "nsecs")
        t = np.array(
            [p["time_from_start"][sec_key] + p["time_from_start"][ns_key] * 1e-9 for p in msg["points"]]
        )
        hands = {}
        for j, name in enumerate(SIDES):
            pos = np.array([[p["transforms"][j]["translation"][a] for a in "xyz"] for p in msg["points"]])
            quat = np.array([[p["transforms"][j]["rotation"][a] for a in "xyzw"] for p in msg["points"]])
            rot = Rotation.from_quat(quat).as_matrix()
            hands[name] = HandPath(
                position=pos, o=rot[:, :, 0], p=rot[:, :, 1], n=rot[:, :, 2], quaternion_xyzw=quat
            )
        return DualArmTrajectory(
            t=t,
            theta=np.asarray(data["theta"], float),
            phi=np.asarray(data["phi"], float),
            left=hands["left"],
            right=hands["right"],
            frame_id=msg["header"]["frame_id"],
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise KnitcapError(f"{source}: malformed ROS trajectory ({exc})") from None


# --------------------------------------------------------------------------- files
TRAJECTORY_FORMATS: tuple[Format, ...] = (
    Format("json", (".json",)),
    Format("csv", (".csv",)),
    Format("npz", (".npz",), binary=True),
    Format("ros", (".ros.json", ".json")),  # a .json name is json unless --format ros says otherwise
)
"""The formats :func:`trajectory_bytes` writes, for :func:`knitcap.fileio.output_target`."""


def format_from_path(path: str | os.PathLike[str]) -> str:
    """The format a file name asks for: ``.ros.json`` is ros, ``.json``/``.csv``/``.npz`` their own."""
    name = Path(path).name.lower()
    if name.endswith(".ros.json"):
        return "ros"
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix in ("json", "csv", "npz"):
        return suffix
    raise KnitcapError(f"cannot tell the trajectory format of {path}; give --format json|csv|npz|ros")


def trajectory_bytes(traj: DualArmTrajectory, fmt: str, ros_version: int = 2) -> bytes:
    """The file content of ``traj`` in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "json":
        data: Any = trajectory_to_dict(traj)
    elif fmt == "ros":
        data = trajectory_to_ros(traj, ros_version)
    elif fmt == "csv":
        return trajectory_to_csv(traj).encode("utf-8")
    elif fmt == "npz":
        return trajectory_to_npz_bytes(traj)
    else:
        raise KnitcapError(f"unknown trajectory format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return (json.dumps(data, indent=2, allow_nan=False) + "\n").encode("utf-8")


def save_trajectory(
    traj: DualArmTrajectory, path: str | os.PathLike[str], fmt: str | None = None, ros_version: int = 2
) -> None:
    """Write ``traj`` to ``path`` atomically in ``fmt`` (default: from the file's name)."""
    write_bytes_atomic(trajectory_bytes(traj, fmt or format_from_path(path), ros_version), path)


def load_trajectory(path: str | os.PathLike[str]) -> DualArmTrajectory:
    """Read any file :func:`save_trajectory` writes (the format from its content)."""
    p = Path(path)
    if not p.exists():
        raise KnitcapError(f"trajectory file not found: {p}")
    if p.suffix.lower() == ".npz":
        return trajectory_from_npz(p)
    text = p.read_text(encoding="utf-8", errors="replace")
    if text.lstrip().startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KnitcapError(f"{p}: not valid JSON ({exc.msg})") from None
        if isinstance(data, dict) and data.get("schema") == ROS_SCHEMA:
            return trajectory_from_ros(data, str(p))
        return trajectory_from_dict(data, str(p))
    return trajectory_from_csv(text, str(p))
