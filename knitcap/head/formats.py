"""Cloud files on disk: PLY (through plyfile), PCD (through pypcd4), NPY / NPZ and XYZ text.

Every reader returns a :class:`RawFrame`: the points as stored (n x 3, or H x W x 3 for an
organised cloud, invalid points included), the viewpoint the file carries (or None) and its frame
name (or None). Every problem is one :class:`~knitcap.errors.KnitcapError` line that names the
file and what is wrong with it; the library's own exception never reaches the user.

* PLY: ASCII, binary little and big endian, any extra vertex properties; the viewpoint is a
  ``comment viewpoint X Y Z`` line (as :func:`write_ply` writes it).
* PCD: ascii, binary and binary_compressed (LZF), any extra fields; the viewpoint is the
  translation of the ``VIEWPOINT`` line; an organised cloud (HEIGHT > 1) keeps its H x W layout.
* NPY / NPZ: an (n, 3) or organised (H, W, 3) array (NPZ: ``points``, ``xyz`` or ``cloud``, else
  the first array; an array ``viewpoint``).
* XYZ text (``.xyz``, ``.txt``, ``.csv``, ``.pts``): three or more numbers a line, separated by
  spaces, commas or semicolons, ``#`` comments.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic

FloatArray = NDArray[np.float64]
CLOUD_SUFFIXES = (".ply", ".pcd", ".npy", ".npz", ".xyz", ".txt", ".csv", ".pts")


@dataclass(frozen=True)
class RawFrame:
    """One frame as a file stores it: ``points`` (n, 3) or (H, W, 3), invalid points included;
    the ``viewpoint`` (camera position in the same frame) and ``frame_id`` when the file says."""

    points: FloatArray
    viewpoint: FloatArray | None = None
    frame_id: str | None = None

    @property
    def organised(self) -> bool:
        return self.points.ndim == 3


# ---------------------------------------------------------------------------------------- PLY
def _read_ply(data: bytes, name: str) -> RawFrame:
    from plyfile import PlyData, PlyElementParseError, PlyParseError

    if not data.startswith(b"ply"):
        raise KnitcapError(f"{name}: not a PLY file (no 'ply' magic)")
    try:
        ply = PlyData.read(io.BytesIO(data))
    except PlyElementParseError as exc:
        raise KnitcapError(f"{name}: the PLY data is truncated or malformed ({exc})") from None
    except (PlyParseError, ValueError, TypeError, KeyError, IndexError, EOFError) as exc:
        raise KnitcapError(f"{name}: malformed PLY header ({exc})") from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise KnitcapError(f"{name}: the PLY file has no vertex element")
    vert = ply["vertex"].data
    fields = vert.dtype.names or ()
    if not {"x", "y", "z"} <= set(fields):
        raise KnitcapError(f"{name}: the PLY vertices have no x, y, z properties")
    if any(vert.dtype[k].kind == "O" for k in "xyz"):
        raise KnitcapError(f"{name}: the PLY x, y, z properties are lists, not numbers")
    pts = np.stack([np.asarray(vert[k], float) for k in "xyz"], axis=1) if len(vert) else np.zeros((0, 3))
    viewpoint = None
    for line in (*ply.comments, *ply.obj_info):
        m = re.search(r"viewpoint\s+(\S+)\s+(\S+)\s+(\S+)", line)
        if m:
            try:
                viewpoint = np.array([float(g) for g in m.groups()])
            except ValueError:
                viewpoint = None
    return RawFrame(pts, viewpoint)


def write_ply(
    path: str | os.PathLike[str],
    points: ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    binary: bool = True,
    comments: tuple[str, ...] = (),
) -> None:
    """Write points (n x 3, float32) as PLY through plyfile, binary little-endian or ASCII,
    atomically; the viewpoint goes into a ``comment viewpoint X Y Z`` line."""
    from plyfile import PlyData, PlyElement

    p = np.asarray(points, float).reshape(-1, 3)
    rec = np.empty(len(p), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for i, k in enumerate("xyz"):
        rec[k] = p[:, i]
    notes = ["written by knitcap", *comments]
    if viewpoint is not None:
        vp = np.asarray(viewpoint, float).reshape(3)
        notes.append(f"viewpoint {vp[0]:.9g} {vp[1]:.9g} {vp[2]:.9g}")
    buf = io.BytesIO()
    PlyData([PlyElement.describe(rec, "vertex")], text=not binary, byte_order="<", comments=notes).write(buf)
    write_bytes_atomic(buf.getvalue(), path)


# ---------------------------------------------------------------------------------------- PCD
def _read_pcd(data: bytes, name: str) -> RawFrame:
    from pydantic import ValidationError
    from pypcd4 import PointCloud as Pcd

    head = data[:4096].decode("latin-1", errors="replace").upper()
    if "FIELDS" not in head or "DATA" not in head:
        raise KnitcapError(f"{name}: not a PCD file (no FIELDS or DATA line)")
    try:
        pcd = Pcd.from_fileobj(io.BufferedReader(io.BytesIO(data)))  # type: ignore[arg-type]
    except ValidationError as exc:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(x) for x in first.get("loc", ())) or "header"
        raise KnitcapError(f"{name}: malformed PCD header ({where}: {first.get('msg', exc)})") from None
    except (ValueError, TypeError, KeyError, IndexError, EOFError, OSError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise KnitcapError(f"{name}: the PCD data is truncated or malformed ({text})") from None
    meta = pcd.metadata
    if not {"x", "y", "z"} <= set(meta.fields):
        raise KnitcapError(f"{name}: the PCD file has no x, y, z fields")
    try:
        pts = np.asarray(pcd.numpy(("x", "y", "z")), float).reshape(-1, 3)
    except (ValueError, TypeError) as exc:
        raise KnitcapError(f"{name}: cannot read x, y, z from the PCD data ({exc})") from None
    if len(pts) != meta.points:
        raise KnitcapError(f"{name}: the PCD file ends after {len(pts)} of {meta.points} points")
    if meta.height > 1 and meta.width * meta.height == len(pts):
        pts = pts.reshape(meta.height, meta.width, 3)
    vp = np.asarray(meta.viewpoint[:3], float)
    return RawFrame(pts, vp)


def write_pcd(
    path: str | os.PathLike[str],
    points: ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    encoding: str = "binary_compressed",
    organized_shape: tuple[int, int] | None = None,
) -> None:
    """Write points as PCD v0.7 (float32 x y z) through pypcd4, ``encoding`` ascii, binary or
    binary_compressed (LZF; pypcd4 falls back to binary when the data does not compress), with the
    VIEWPOINT line; ``organized_shape`` = (height, width) keeps an organised layout (NaN included)."""
    from pypcd4 import Encoding
    from pypcd4 import PointCloud as Pcd

    p = np.asarray(points, float).reshape(-1, 3)
    h, w = organized_shape if organized_shape is not None else (1, len(p))
    if h * w != len(p):
        raise KnitcapError(f"organised shape {h} x {w} does not match {len(p)} points")
    try:
        enc = Encoding(encoding)
    except ValueError:
        raise KnitcapError(
            f"PCD encoding must be ascii, binary or binary_compressed, got {encoding!r}"
        ) from None
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, float).reshape(3)
    pcd = Pcd.from_xyz_points(p.astype(np.float32))
    pcd.metadata.width, pcd.metadata.height = int(w), int(h)
    pcd.metadata.viewpoint = (float(vp[0]), float(vp[1]), float(vp[2]), 1.0, 0.0, 0.0, 0.0)
    buf = io.BytesIO()
    pcd.save(buf, encoding=enc)
    write_bytes_atomic(buf.getvalue(), path)


# ---------------------------------------------------------------------------------------- NumPy, text
def _read_numpy(path: Path, name: str) -> RawFrame:
    viewpoint = None
    try:
        obj = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise KnitcapError(f"{name}: not a readable NumPy file ({exc})") from None
    if isinstance(obj, np.lib.npyio.NpzFile):
        with obj:
            keys = list(obj.keys())
            if not keys:
                raise KnitcapError(f"{name}: the NPZ file holds no arrays")
            key = next((k for k in ("points", "xyz", "cloud") if k in keys), keys[0])
            arr = np.asarray(obj[key])
            if "viewpoint" in keys:
                viewpoint = np.asarray(obj["viewpoint"], float).reshape(-1)[:3]
    else:
        arr = np.asarray(obj)
    if arr.dtype.kind not in "fiu":
        raise KnitcapError(f"{name}: the point array is not numeric (dtype {arr.dtype})")
    if arr.ndim == 3 and arr.shape[2] >= 3:
        arr = arr[:, :, :3]
    elif arr.ndim == 2 and arr.shape[1] >= 3:
        arr = arr[:, :3]
    else:
        raise KnitcapError(f"{name}: expected an n x 3 or H x W x 3 array, got shape {arr.shape}")
    return RawFrame(arr.astype(float), viewpoint)


def _read_xyz(data: bytes, name: str) -> RawFrame:
    rows = []
    for ln in data.decode("latin-1").splitlines():
        ln = ln.split("#", 1)[0].strip()
        if not ln:
            continue
        tok = re.split(r"[\s,;]+", ln)
        if len(tok) < 3:
            raise KnitcapError(f"{name}: an XYZ line needs three numbers, got {ln!r}")
        try:
            rows.append([float(t) for t in tok[:3]])
        except ValueError:
            raise KnitcapError(f"{name}: non-numeric XYZ line {ln!r}") from None
    return RawFrame(np.asarray(rows, float) if rows else np.zeros((0, 3)))


def read_cloud_file(path: str | os.PathLike[str]) -> RawFrame:
    """One cloud file as stored (see the module docstring); the format comes from the suffix."""
    p = Path(path)
    name = str(p)
    if not p.exists():
        raise KnitcapError(f"cloud file not found: {p}")
    if p.is_dir():
        raise KnitcapError(f"cloud path is a folder, not a file: {p}")
    suffix = p.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise KnitcapError(
            f"{name}: unknown cloud format {suffix!r} (use .ply, .pcd, .npy, .npz, .xyz, a depth .png with "
            "--camera-info, or a ROS bag .bag/.db3/.mcap with --topic)"
        )
    try:
        size = p.stat().st_size
        data = b"" if suffix in (".npy", ".npz") else p.read_bytes()
    except OSError as exc:
        raise KnitcapError(f"cannot read cloud file {p}: {exc}") from None
    if size == 0 or (suffix not in (".npy", ".npz") and not data.strip()):
        raise KnitcapError(f"{name}: the file is empty")
    if suffix in (".npy", ".npz"):
        return _read_numpy(p, name)
    if suffix == ".ply":
        return _read_ply(data, name)
    if suffix == ".pcd":
        return _read_pcd(data, name)
    return _read_xyz(data, name)


def write_cloud_file(
    path: str | os.PathLike[str], points: ArrayLike, *, viewpoint: ArrayLike | None = None
) -> None:
    """Write a cloud in the format its suffix names (.ply, .pcd, .npy, .npz, .xyz, .txt); PCD and
    NumPy keep an organised (H, W, 3) layout."""
    p = Path(path)
    suffix = p.suffix.lower()
    pts = np.asarray(points, float)
    if suffix == ".ply":
        write_ply(p, pts.reshape(-1, 3), viewpoint=viewpoint)
    elif suffix == ".pcd":
        shape = pts.shape[:2] if pts.ndim == 3 else None
        write_pcd(p, pts.reshape(-1, 3), viewpoint=viewpoint, organized_shape=shape)
    elif suffix in (".npy", ".npz"):
        buf = io.BytesIO()
        if suffix == ".npy":
            np.save(buf, pts)
        else:
            extra = {} if viewpoint is None else {"viewpoint": np.asarray(viewpoint, float)}
            np.savez(buf, points=pts, **extra)
        write_bytes_atomic(buf.getvalue(), p)
    elif suffix in (".xyz", ".txt"):
        text = "".join(f"{x:.7g} {y:.7g} {z:.7g}\n" for x, y, z in pts.reshape(-1, 3))
        write_bytes_atomic(text.encode("ascii"), p)
    else:
        raise KnitcapError(f"{p}: unknown cloud format {suffix!r} (use .ply, .pcd, .npy, .npz or .xyz)")
