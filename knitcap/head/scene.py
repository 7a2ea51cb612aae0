"""A head on a table seen by the virtual depth camera: the test scene of paper §VII-A.

The world frame has +z up. A head mesh is first brought into the mannequin's convention (metres,
face toward +y, +z up; :func:`orient_mesh`), then anchored: for the mannequin the anchor is the
centre of its ground-truth ellipsoid (the mesh origin); for any other mesh it is the point 0.10 m
below the top of the scaled mesh, horizontally at the centre of its top 5 cm, which is where the
mannequin's ellipsoid centre lies relative to its crown.
``mesh2world`` then turns the head by ``yaw`` about +z and moves the anchor to ``head_position``;
the camera sits at the paper's default pose (0.9 m away, looking 45 degrees down, from +y) unless
given. The ground truth of a frame (poses, intrinsics, the mannequin's head model in the world
frame) is written beside the cloud as ``<cloud>.truth.json`` (schema ``knitcap.depth-truth/1``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import write_json_atomic
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.camera import DepthFrame, DepthIntrinsics, default_camera_pose, placement
from knitcap.head.cloud_io import parse_up, write_cloud
from knitcap.head.model import HeadModel
from knitcap.head.sensors import render_depth

FloatArray = NDArray[np.float64]
TRUTH_SCHEMA = "knitcap.depth-truth/1"
#: Height of the anchor below the top of a mesh, metres (the mannequin's c at scale 1).
ANCHOR_BELOW_TOP = 0.10


def orientation_matrix(up: str | ArrayLike = "z", front: str | ArrayLike = "y") -> FloatArray:
    """The rotation (3 x 3) taking a mesh whose up is ``up`` and whose face looks along ``front``
    to the mannequin's convention (+z up, face toward +y)."""
    z = parse_up(up)
    y = parse_up(front)
    y = y - (y @ z) * z
    if np.linalg.norm(y) < 1e-6:
        raise KnitcapError("the mesh's front and up directions must not be parallel")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=0)


def load_mesh(path: str | os.PathLike[str]):
    """A triangle mesh from any file trimesh reads (GLB, PLY, OBJ, STL, ...), all parts merged."""
    import trimesh

    p = Path(path)
    if not p.exists():
        raise KnitcapError(f"mesh file not found: {p}")
    try:
        mesh = trimesh.load(p, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise KnitcapError(f"cannot read mesh {p}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise KnitcapError(f"{p}: no triangles in the mesh")
    return mesh


def prepare_mesh(mesh: Any, *, scale: float = 1.0, up: str = "z", front: str = "y", anchor: str = "top"):
    """Scale and orient ``mesh`` to the mannequin convention and move its anchor to the origin
    (``anchor="top"``: 0.10 m below the top of the bounding box, at the top's horizontal centre;
    ``"origin"``: keep the mesh origin). Returns a new mesh."""
    if not np.isfinite(scale) or scale <= 0:
        raise KnitcapError(f"scale must be > 0, got {scale}")
    m = mesh.copy()
    m.apply_scale(scale)
    rot = np.eye(4)
    rot[:3, :3] = orientation_matrix(up, front)
    m.apply_transform(rot)
    if anchor == "top":
        v = np.asarray(m.vertices)
        top = v[:, 2].max()
        near_top = v[v[:, 2] > top - 0.05]
        centre = 0.5 * (near_top.min(axis=0) + near_top.max(axis=0))
        m.apply_translation([-centre[0], -centre[1], -(top - ANCHOR_BELOW_TOP)])
    elif anchor != "origin":
        raise KnitcapError(f"anchor must be 'top' or 'origin', got {anchor!r}")
    return m


def check_head_size(mesh: Any, source: str = "the mesh") -> None:
    """Refuse a prepared mesh whose head is not human-sized: the half-widths (x, y) of its top
    0.2 m must lie in the range of :data:`knitcap.head.model.HUMAN_SEMI_AXIS_RANGE` (a units
    mistake in ``--scale`` is the usual cause)."""
    from knitcap.head.model import HUMAN_SEMI_AXIS_RANGE

    v = np.asarray(mesh.vertices, float)
    top = v[:, 2].max()
    cap = v[v[:, 2] > top - 0.2]
    half = 0.5 * np.ptp(cap[:, :2], axis=0)
    lo, hi = HUMAN_SEMI_AXIS_RANGE
    if np.all((half >= lo) & (half <= hi)):
        return
    raise KnitcapError(
        f"{source}: after scaling, its head is {2 * half[0] * 100:.3g} x {2 * half[1] * 100:.3g} cm across "
        f"(a human head's half-widths lie in [{lo * 100:g}, {hi * 100:g}] cm): check --scale "
        "(metres per mesh unit, e.g. 0.001 for a mesh in millimetres)"
    )


@dataclass(frozen=True)
class Scene:
    """What :func:`render_scene` rendered: the frame and the ground truth (``head_truth`` in the
    world frame when the mesh is the mannequin, else None)."""

    frame: DepthFrame
    head_truth: HeadModel | None
    seed: int
    yaw: float
    head_position: FloatArray


def head_in_world(head: HeadModel, mesh2world: ArrayLike) -> HeadModel:
    """A head model given in the mesh frame, moved into the world by ``mesh2world`` (4 x 4)."""
    t = np.asarray(mesh2world, float)
    r, c = t[:3, :3], t[:3, 3]
    e = head.ellipsoid
    ell = Ellipsoid.from_rotation(r @ e.center + c, r @ e.head2world, e.semi_axes)
    nose = None if head.nose_tip is None else r @ head.nose_tip + c
    plane = None
    if head.symmetry_plane is not None:
        plane = (r @ head.symmetry_plane[0] + c, r @ head.symmetry_plane[1])
    return HeadModel(
        ellipsoid=ell, frame_id="world", nose_tip=nose, symmetry_plane=plane, extra=dict(head.extra)
    )


def render_scene(
    mesh: Any,
    *,
    head_position: ArrayLike = (0.0, 0.0, 0.0),
    yaw_deg: float = 0.0,
    camera2world: ArrayLike | None = None,
    head_truth: HeadModel | None = None,
    seed: int = 0,
    noise: bool = True,
    intrinsics: DepthIntrinsics | None = None,
    sensor: str = "kinect1",
) -> Scene:
    """Render a prepared mesh (see :func:`prepare_mesh`) turned by ``yaw_deg`` and moved to
    ``head_position``, by the virtual depth ``sensor`` (:mod:`knitcap.head.sensors`; default pose:
    paper §VII-A), with noise seeded by ``seed``. ``head_truth`` (mesh frame) is carried into the
    world frame."""
    pos = np.asarray(head_position, float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise KnitcapError("head position must be three finite numbers")
    m2w = placement(pos, math.radians(yaw_deg))
    cam = default_camera_pose() if camera2world is None else np.asarray(camera2world, float)
    frame = render_depth(
        mesh, cam, mesh2world=m2w, sensor=sensor, intrinsics=intrinsics, noise=noise, quantize=noise, rng=seed
    )
    truth = None if head_truth is None else head_in_world(head_truth, m2w)
    return Scene(frame=frame, head_truth=truth, seed=int(seed), yaw=math.radians(yaw_deg), head_position=pos)


def truth_path(cloud_path: str | os.PathLike[str]) -> Path:
    """Where the ground truth of a rendered cloud goes: ``<cloud>.truth.json``."""
    p = Path(cloud_path)
    return p.with_name(p.name + ".truth.json")


OPTICAL_FRAME = "camera_depth_optical_frame"
"""The frame name of what ``render-depth`` writes in the camera's own frame (PNG and bags)."""


def write_scene(
    scene: Scene,
    cloud_path: str | os.PathLike[str],
    *,
    mesh_source: str = "",
    extra_frames: list[DepthFrame] | None = None,
) -> Path:
    """Write the frame and its ground truth (``<out>.truth.json``) beside it. Cloud files
    (.ply, .pcd, .npy, .npz, .xyz) are in the world frame: PLY/XYZ get the valid points, PCD and
    NumPy the organised H x W layout with NaN, PLY/PCD carry the viewpoint. A depth image (.png,
    16-bit mm, with ``<out>.camera_info.json``) and a ROS bag (.bag, .db3, .mcap; PointCloud2 on
    /camera/depth/points, ``extra_frames`` as further messages) are in the camera's optical frame
    :data:`OPTICAL_FRAME`, with ``<out>.camera2world.json``: the extrinsics that map them to the world."""
    p = Path(cloud_path)
    f = scene.frame
    suffix = p.suffix.lower()
    if suffix in (".png", ".bag", ".db3", ".mcap"):
        from knitcap.head.frames import Transform, save_extrinsics

        frames = [f, *(extra_frames or [])]
        if suffix == ".png":
            from knitcap.head.depth_image import (
                camera_info_of,
                camera_info_path,
                write_camera_info,
                write_depth_png,
            )

            i = f.intrinsics
            write_depth_png(p, f.depth)
            write_camera_info(
                camera_info_path(p), camera_info_of(i.width, i.height, i.fx, i.fy, i.cx, i.cy, OPTICAL_FRAME)
            )
        else:
            from knitcap.head.rosbag import write_pointcloud2_bag

            inv = np.linalg.inv(f.camera2world)
            optical = [fr.points @ inv[:3, :3].T + inv[:3, 3] for fr in frames]
            p = write_pointcloud2_bag(p, optical, frame_id=OPTICAL_FRAME)
        save_extrinsics(
            Transform(f.camera2world, "world", OPTICAL_FRAME), p.with_name(p.name + ".camera2world.json")
        )
    else:
        organised = suffix in (".npy", ".npz", ".pcd")
        write_cloud(p, f.points if organised else f.valid_points(), viewpoint=f.viewpoint)
    truth: dict[str, Any] = {
        "schema": TRUTH_SCHEMA,
        "frame_id": "world",
        "mesh": mesh_source,
        "mesh2world": f.mesh2world.tolist(),
        "camera2world": f.camera2world.tolist(),
        "camera_frame": "optical (x right, y down, z forward)",
        "viewpoint": f.viewpoint.tolist(),
        "intrinsics": f.intrinsics.to_dict(),
        "seed": scene.seed,
        "yaw": scene.yaw,
        "head_position": scene.head_position.tolist(),
        "n_valid_points": int(f.valid.sum()),
    }
    if scene.head_truth is not None:
        truth["head"] = scene.head_truth.to_dict()
    out = truth_path(p)
    write_json_atomic(truth, out)
    return p
