"""Depth clouds from ROS recordings: ``sensor_msgs/PointCloud2`` messages in a ROS 1 ``.bag`` or a
ROS 2 bag (``.db3`` SQLite or ``.mcap``, or the bag's folder), read with ``rosbags``.

``fit-head REC --topic /camera/depth/points [--frame K | --frames K:L]`` takes message K of the topic
(0 = the first; default 0), or messages K to L - 1 (Python's slice rule) to be fused. Each message
becomes a :class:`~knitcap.head.formats.RawFrame`: organised (H x W x 3) when the message is
(height > 1), in metres (REP 103), in the message's ``header.frame_id``, seen from that frame's
origin (the viewpoint of a depth camera's cloud). Fields may be any of PointField's types, at any
offsets, with padding between rows (``row_step``), in either byte order.

:func:`write_pointcloud2_bag` writes such recordings (the tests use it; so can anyone who wants to
hand a rendered frame to ROS tools).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from knitcap.errors import KnitcapError
from knitcap.head.formats import RawFrame

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
#: sensor_msgs/PointField datatypes (INT8 = 1 ... FLOAT64 = 8) as NumPy type codes.
POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: A cap on the messages one fit reads (a typo like --frames 0:1000000 is refused).
MAX_FRAMES = 300


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True for a ``.bag``, ``.db3`` or ``.mcap`` file, or a ROS 2 bag folder (``metadata.yaml``)."""
    p = Path(path)
    return p.suffix.lower() in BAG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").exists())


def parse_frames(frame: int | None, frames: str | None) -> slice:
    """``--frame K`` or ``--frames K:L`` to a slice of message indices (default: message 0)."""
    from knitcap.checks import check_int

    if frame is not None and frames is not None:
        raise KnitcapError("give --frame K or --frames K:L, not both")
    if frames is not None:
        parts = frames.split(":")
        if len(parts) != 2:
            raise KnitcapError(f"--frames must be K:L (messages K to L - 1), got {frames!r}")
        try:
            k, stop = (int(x) for x in parts)
        except ValueError:
            raise KnitcapError(f"--frames must be two integers K:L, got {frames!r}") from None
        k = check_int("--frames K", k, 0, 10**9)
        stop = check_int("--frames L", stop, k + 1, k + MAX_FRAMES)
        return slice(k, stop)
    k = 0 if frame is None else check_int("--frame", frame, 0, 10**9)
    return slice(k, k + 1)


def pointcloud2_to_array(msg: Any, name: str = "PointCloud2") -> np.ndarray:
    """x, y, z of a ``sensor_msgs/PointCloud2`` message as float64, (H, W, 3) when organised
    (height > 1) else (n, 3); NaN stays NaN (the invalid points of an organised cloud)."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(fields):
        raise KnitcapError(f"{name}: the PointCloud2 has no x, y, z fields (it has {', '.join(fields)})")
    h, w, step, row = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    endian = ">" if msg.is_bigendian else "<"
    cols = {}
    for k in "xyz":
        f = fields[k]
        if f.datatype not in POINTFIELD_TYPES:
            raise KnitcapError(f"{name}: PointField {k} has an unknown datatype {f.datatype}")
        cols[k] = (f.offset, np.dtype(endian + POINTFIELD_TYPES[f.datatype]))
        if f.offset + cols[k][1].itemsize > step:
            raise KnitcapError(f"{name}: PointField {k} lies outside the point_step of {step} bytes")
    data = np.asarray(msg.data, dtype=np.uint8)
    if h * w == 0:
        return np.zeros((0, 3))
    if row < w * step or len(data) < h * row:
        raise KnitcapError(f"{name}: the PointCloud2 holds {len(data)} bytes, not {h} rows of {row} bytes")
    rows = data[: h * row].reshape(h, row)[:, : w * step].reshape(h * w, step)
    out = np.empty((h * w, 3))
    for i, k in enumerate("xyz"):
        off, dt = cols[k]
        out[:, i] = rows[:, off : off + dt.itemsize].copy().view(dt).ravel()
    return out.reshape(h, w, 3) if h > 1 else out


def read_bag_frames(
    path: str | os.PathLike[str], topic: str | None, frames: slice = slice(0, 1)
) -> list[RawFrame]:
    """The PointCloud2 messages ``frames`` (a slice of message indices) of ``topic`` in a ROS 1 or
    ROS 2 bag, each as a :class:`RawFrame` (viewpoint: the origin of the message's frame)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise KnitcapError(f"bag not found: {p}")
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise KnitcapError(f"{p}: not a readable ROS bag ({text})") from None
    try:
        clouds = sorted({c.topic for c in reader.connections if c.msgtype == POINTCLOUD2})
        if topic is None:
            if len(clouds) != 1:
                listed = ", ".join(clouds) or "none"
                raise KnitcapError(f"{p}: give --topic (PointCloud2 topics in the bag: {listed})")
            topic = clouds[0]
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            listed = ", ".join(clouds) or "none"
            raise KnitcapError(f"{p}: no topic {topic!r} in the bag (PointCloud2 topics: {listed})")
        if any(c.msgtype != POINTCLOUD2 for c in conns):
            raise KnitcapError(f"{p}: topic {topic} carries {conns[0].msgtype}, not sensor_msgs/PointCloud2")
        count = sum(c.msgcount for c in conns)
        start, stop = frames.start or 0, frames.stop
        if start >= count or (stop is not None and stop > count):
            raise KnitcapError(
                f"{p}: topic {topic} has {count} messages (0..{count - 1}); "
                f"messages {start}..{(stop or count) - 1} "
                "were asked for"
            )
        out: list[RawFrame] = []
        for i, (con, _t, raw) in enumerate(reader.messages(connections=conns)):
            if i < start:
                continue
            if stop is not None and i >= stop:
                break
            try:
                msg = reader.deserialize(raw, con.msgtype)
            except Exception as exc:  # rosbags raises several types for a damaged message
                raise KnitcapError(
                    f"{p}: message {i} of {topic} cannot be decoded ({type(exc).__name__})"
                ) from None
            arr = pointcloud2_to_array(msg, f"{p}: message {i} of {topic}")
            out.append(RawFrame(arr, np.zeros(3), str(msg.header.frame_id) or None))
    finally:
        reader.close()
    return out


def write_pointcloud2_bag(
    path: str | os.PathLike[str],
    clouds: Sequence[ArrayLike],
    *,
    topic: str = "/camera/depth/points",
    frame_id: str = "camera_depth_optical_frame",
    period: float = 1 / 30,
) -> Path:
    """Write clouds ((H, W, 3) or (n, 3), metres, float32 x y z) as PointCloud2 messages: a ROS 1
    bag for ``.bag``, else a ROS 2 bag folder (``.db3``: SQLite, ``.mcap``: MCAP) named after the
    path's stem. Returns the file to give to ``fit-head``."""
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    ros1 = p.suffix.lower() == ".bag"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    t = ts.types
    pc2, field, header, stamp_t = (
        t["sensor_msgs/msg/PointCloud2"],
        t["sensor_msgs/msg/PointField"],
        t["std_msgs/msg/Header"],
        t["builtin_interfaces/msg/Time"],
    )
    fields = [field(name=k, offset=4 * i, datatype=7, count=1) for i, k in enumerate("xyz")]

    def message(i: int, cloud: ArrayLike) -> Any:
        arr = np.asarray(cloud, np.float32)
        h, w = (arr.shape[0], arr.shape[1]) if arr.ndim == 3 else (1, len(arr))
        ns = round(i * period * 1e9)
        hdr = dict(stamp=stamp_t(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame_id)
        if ros1:
            hdr["seq"] = i
        data = np.ascontiguousarray(arr.reshape(-1, 3).astype("<f4")).view(np.uint8).ravel()
        return pc2(
            header=header(**hdr),
            height=h,
            width=w,
            fields=fields,
            is_bigendian=False,
            point_step=12,
            row_step=12 * w,
            data=data,
            is_dense=False,
        )

    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        p.unlink(missing_ok=True)
        with Writer1(p) as writer:
            con = writer.add_connection(topic, pc2.__msgtype__, typestore=ts)
            for i, c in enumerate(clouds):
                writer.write(
                    con, round(i * period * 1e9) + 1, ts.serialize_ros1(message(i, c), pc2.__msgtype__)
                )
        return p
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if p.suffix.lower() == ".mcap" else StoragePlugin.SQLITE3
    folder = p.with_suffix("")
    if folder.exists():
        raise KnitcapError(
            f"a ROS 2 bag is a folder, and {folder} exists already: remove it or choose another name"
        )
    with Writer(folder, version=9, storage_plugin=plugin) as writer:
        con = writer.add_connection(topic, pc2.__msgtype__, typestore=ts)
        for i, c in enumerate(clouds):
            writer.write(con, round(i * period * 1e9) + 1, ts.serialize_cdr(message(i, c), pc2.__msgtype__))
    return folder / (folder.name + (".mcap" if plugin == StoragePlugin.MCAP else ".db3"))
