"""Point-cloud input and output for the head pipeline (paper §III).

Reads PLY (ASCII, binary little- and big-endian), PCD (ascii, binary), NPY / NPZ (n x 3, or organised
H x W x 3) and XYZ text (three or more columns, spaces or commas, ``#`` comments). Points with a NaN
or infinite coordinate, and points at exactly (0, 0, 0) (how many sensors mark "no return"), are
invalid and dropped.

Units and frames: the library works in metres. ``units="mm"`` divides by 1000; a cloud read as
metres whose spread exceeds :data:`MM_SPREAD` (m) looks like millimetres and gets a warning. The
pipeline wants +z up: ``up`` names the cloud's up axis (``"z"``, ``"-y"``, ``"0,1,0"``, ...), and the
cloud is rotated by :func:`up_rotation` so that it becomes +z (``PointCloud.cloud2fit`` keeps that
rotation to map results back). The viewpoint (the camera position) comes from the caller, else from
the file (PCD ``VIEWPOINT``, a PLY comment ``viewpoint X Y Z``, an NPZ array ``viewpoint``), else the
origin.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic

FloatArray = NDArray[np.float64]

#: A cloud whose robust spread (95th percentile distance from the median point) exceeds this many
#: "metres" is most likely in millimetres.
MM_SPREAD = 20.0

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


@dataclass(frozen=True)
class PointCloud:
    """Valid points (n x 3, metres) in the fitting frame (+z up), the viewpoint in the same frame
    (``viewpoint_known`` False when neither the caller nor the file gave one and it is the origin),
    and ``cloud2fit``, the rotation from the file's frame to the fitting frame."""

    points: FloatArray
    viewpoint: FloatArray
    cloud2fit: FloatArray = field(default_factory=lambda: np.eye(3))
    source: str = ""
    n_read: int = 0
    warnings: tuple[str, ...] = ()
    viewpoint_known: bool = True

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
def _read_ply(data: bytes, name: str) -> tuple[FloatArray, FloatArray | None]:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise KnitcapError(f"{name}: not a PLY file (no 'ply' magic or 'end_header')")
    nl = data.find(b"\n", end)
    body = data[nl + 1 :] if nl >= 0 else b""
    header = data[:end].decode("latin-1").splitlines()
    fmt = None
    viewpoint = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header[1:]:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] in ("comment", "obj_info"):
            m = re.search(r"viewpoint\s+(\S+)\s+(\S+)\s+(\S+)", line)
            if m:
                try:
                    viewpoint = np.array([float(g) for g in m.groups()])
                except ValueError:
                    viewpoint = None
        elif tok[0] == "element":
            try:
                elements.append((tok[1], int(tok[2]), []))
            except (IndexError, ValueError):
                raise KnitcapError(f"{name}: malformed PLY element line {line!r}") from None
        elif tok[0] == "property":
            if not elements:
                raise KnitcapError(f"{name}: PLY property before any element")
            if tok[1] == "list":
                elements[-1][2].append(("list:" + tok[2] + ":" + tok[3], tok[4]))
            else:
                elements[-1][2].append((tok[1], tok[2]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise KnitcapError(f"{name}: unknown PLY format {fmt!r}")
    if not elements or elements[0][0] != "vertex":
        raise KnitcapError(f"{name}: the PLY file has no vertex element first")
    _, count, props = elements[0]
    names = [p[1] for p in props]
    if not {"x", "y", "z"} <= set(names):
        raise KnitcapError(f"{name}: the PLY vertices have no x, y, z properties")
    if any(p[0].startswith("list:") for p in props):
        raise KnitcapError(f"{name}: list properties on PLY vertices are not supported")
    for ptype, _ in props:
        if ptype not in _PLY_TYPES:
            raise KnitcapError(f"{name}: unknown PLY property type {ptype!r}")
    if fmt == "ascii":
        lines = body.decode("latin-1").split("\n")
        rows = [ln.split() for ln in lines[: count + 1] if ln.strip()][:count]
        if len(rows) < count:
            raise KnitcapError(f"{name}: the PLY file ends after {len(rows)} of {count} vertices")
        try:
            table = np.asarray([[float(t) for t in r[: len(props)]] for r in rows], float).reshape(count, -1)
        except ValueError:
            raise KnitcapError(f"{name}: non-numeric vertex data in the PLY file") from None
        cols = [names.index(k) for k in "xyz"]
        pts = table[:, cols] if count else np.zeros((0, 3))
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(n, endian + _PLY_TYPES[t]) for t, n in props])
        need = dtype.itemsize * count
        if len(body) < need:
            raise KnitcapError(f"{name}: the PLY file ends before its {count} vertices")
        rec = np.frombuffer(body[:need], dtype=dtype, count=count)
        pts = np.stack([rec[k].astype(float) for k in "xyz"], axis=1)
    return pts, viewpoint


def _read_pcd(data: bytes, name: str) -> tuple[FloatArray, FloatArray | None]:
    fields: list[str] = []
    sizes: list[int] = []
    types: list[str] = []
    counts: list[int] = []
    npoints = None
    viewpoint = None
    pos = 0
    datatype = None
    while pos < len(data):
        nl = data.find(b"\n", pos)
        nl = len(data) if nl < 0 else nl
        line = data[pos:nl].decode("latin-1").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        key = tok[0].upper()
        try:
            if key == "FIELDS":
                fields = tok[1:]
            elif key == "SIZE":
                sizes = [int(t) for t in tok[1:]]
            elif key == "TYPE":
                types = tok[1:]
            elif key == "COUNT":
                counts = [int(t) for t in tok[1:]]
            elif key == "POINTS":
                npoints = int(tok[1])
            elif key == "VIEWPOINT":
                viewpoint = np.array([float(t) for t in tok[1:4]])
            elif key == "DATA":
                datatype = tok[1].lower()
                break
        except (ValueError, IndexError):
            raise KnitcapError(f"{name}: malformed PCD header line {line!r}") from None
    if datatype is None or not fields:
        raise KnitcapError(f"{name}: not a PCD file (no FIELDS or DATA line)")
    if not {"x", "y", "z"} <= set(fields):
        raise KnitcapError(f"{name}: the PCD file has no x, y, z fields")
    counts = counts or [1] * len(fields)
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise KnitcapError(f"{name}: PCD FIELDS, SIZE, TYPE and COUNT disagree in length")
    body = data[pos:]
    if datatype == "ascii":
        rows = [ln.split() for ln in body.decode("latin-1").splitlines() if ln.strip()]
        if npoints is not None:
            rows = rows[:npoints]
        width = sum(counts)
        try:
            table = np.asarray([[float(t) for t in r] for r in rows if len(r) >= width], float)
        except ValueError:
            raise KnitcapError(f"{name}: non-numeric point data in the PCD file") from None
        if npoints is not None and len(table) < npoints:
            raise KnitcapError(f"{name}: the PCD file ends after {len(table)} of {npoints} points")
        offsets = np.cumsum([0, *counts])[:-1]
        cols = [int(offsets[fields.index(k)]) for k in "xyz"]
        pts = table[:, cols] if len(table) else np.zeros((0, 3))
    elif datatype == "binary":
        if npoints is None:
            raise KnitcapError(f"{name}: binary PCD without POINTS")
        kinds = {"F": "f", "I": "i", "U": "u"}
        try:
            dtype = np.dtype(
                [
                    (f, f"<{kinds[t.upper()]}{s}", (c,))
                    for f, s, t, c in zip(fields, sizes, types, counts, strict=True)
                ]
            )
        except (KeyError, TypeError):
            raise KnitcapError(f"{name}: unknown PCD field type in {types}") from None
        need = dtype.itemsize * npoints
        if len(body) < need:
            raise KnitcapError(f"{name}: the PCD file ends before its {npoints} points")
        rec = np.frombuffer(body[:need], dtype=dtype, count=npoints)
        pts = np.stack([rec[k][:, 0].astype(float) for k in "xyz"], axis=1)
    else:
        raise KnitcapError(f"{name}: PCD DATA {datatype} is not supported (use ascii or binary)")
    return pts, viewpoint


def _read_numpy(path: Path, name: str) -> tuple[FloatArray, FloatArray | None]:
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
        arr = arr[:, :, :3].reshape(-1, 3)
    elif arr.ndim == 2 and arr.shape[1] >= 3:
        arr = arr[:, :3]
    else:
        raise KnitcapError(f"{name}: expected an n x 3 or H x W x 3 array, got shape {arr.shape}")
    return arr.astype(float), viewpoint


def _read_xyz(data: bytes, name: str) -> tuple[FloatArray, FloatArray | None]:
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
    return (np.asarray(rows, float) if rows else np.zeros((0, 3))), None


def read_points(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray | None]:
    """All points of a cloud file as stored (n x 3, invalid ones included) and the viewpoint it
    carries (or None). The format comes from the suffix; a one-line error on any problem."""
    p = Path(path)
    name = str(p)
    if not p.exists():
        raise KnitcapError(f"cloud file not found: {p}")
    if p.is_dir():
        raise KnitcapError(f"cloud path is a folder, not a file: {p}")
    suffix = p.suffix.lower()
    if suffix in (".npy", ".npz"):
        if p.stat().st_size == 0:
            raise KnitcapError(f"{name}: the file is empty")
        return _read_numpy(p, name)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KnitcapError(f"cannot read cloud file {p}: {exc}") from None
    if not data.strip():
        raise KnitcapError(f"{name}: the file is empty")
    if suffix == ".ply":
        return _read_ply(data, name)
    if suffix == ".pcd":
        return _read_pcd(data, name)
    if suffix in (".xyz", ".txt", ".csv", ".pts"):
        return _read_xyz(data, name)
    raise KnitcapError(f"{name}: unknown cloud format {suffix!r} (use .ply, .pcd, .npy, .npz or .xyz)")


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
    path: str | os.PathLike[str],
    *,
    units: str = "m",
    up: str | ArrayLike = "z",
    viewpoint: ArrayLike | None = None,
) -> PointCloud:
    """Read a cloud for the head pipeline: drop invalid points, convert to metres, rotate so that
    ``up`` becomes +z. ``viewpoint`` is given in the file's frame and units (default: the file's,
    else the origin). Raises :class:`KnitcapError` for an empty or all-invalid cloud."""
    if units not in ("m", "mm"):
        raise KnitcapError(f"units must be 'm' or 'mm', got {units!r}")
    raw, file_vp = read_points(path)
    return cloud_from_points(raw, units=units, up=up, viewpoint=file_vp if viewpoint is None else viewpoint,
                             source=str(path))  # fmt: skip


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
    if raw.ndim == 3 and raw.shape[-1] == 3:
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
    )


# ---------------------------------------------------------------------------------------- writers
def write_ply(
    path: str | os.PathLike[str],
    points: ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    binary: bool = True,
    comments: tuple[str, ...] = (),
) -> None:
    """Write points (n x 3, float32) as PLY, binary little-endian or ASCII, atomically; the
    viewpoint goes into a ``comment viewpoint X Y Z`` line."""
    p = np.asarray(points, float).reshape(-1, 3)
    lines = [
        "ply",
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
        "comment written by knitcap",
    ]
    lines += [f"comment {c}" for c in comments]
    if viewpoint is not None:
        vp = np.asarray(viewpoint, float).reshape(3)
        lines.append(f"comment viewpoint {vp[0]:.9g} {vp[1]:.9g} {vp[2]:.9g}")
    lines += [
        f"element vertex {len(p)}",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
    ]
    head = ("\n".join(lines) + "\n").encode("ascii")
    if binary:
        body = p.astype("<f4").tobytes()
    else:
        body = "".join(f"{x:.7g} {y:.7g} {z:.7g}\n" for x, y, z in p.astype(np.float32)).encode("ascii")
    write_bytes_atomic(head + body, path)


def write_pcd(
    path: str | os.PathLike[str],
    points: ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    binary: bool = True,
    organized_shape: tuple[int, int] | None = None,
) -> None:
    """Write points as PCD v0.7 (float32 x y z), binary or ASCII, with the VIEWPOINT line;
    ``organized_shape`` = (height, width) keeps an organised cloud's layout (NaN points included)."""
    p = np.asarray(points, float).reshape(-1, 3)
    h, w = organized_shape if organized_shape is not None else (1, len(p))
    if h * w != len(p):
        raise KnitcapError(f"organised shape {h} x {w} does not match {len(p)} points")
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, float).reshape(3)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format (written by knitcap)\nVERSION 0.7\n"
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {w}\nHEIGHT {h}\nVIEWPOINT {vp[0]:.9g} {vp[1]:.9g} {vp[2]:.9g} 1 0 0 0\n"
        f"POINTS {len(p)}\nDATA {'binary' if binary else 'ascii'}\n"
    )
    if binary:
        body = p.astype("<f4").tobytes()
    else:
        body = "".join(f"{x:.7g} {y:.7g} {z:.7g}\n" for x, y, z in p.astype(np.float32)).encode("ascii")
    write_bytes_atomic(header.encode("ascii") + body, path)


def write_cloud(
    path: str | os.PathLike[str], points: ArrayLike, *, viewpoint: ArrayLike | None = None
) -> None:
    """Write a cloud in the format its suffix names (.ply, .pcd, .npy, .npz, .xyz)."""
    p = Path(path)
    suffix = p.suffix.lower()
    pts = np.asarray(points, float)
    if suffix == ".ply":
        write_ply(p, pts.reshape(-1, 3), viewpoint=viewpoint)
    elif suffix == ".pcd":
        shape = pts.shape[:2] if pts.ndim == 3 else None
        write_pcd(p, pts.reshape(-1, 3), viewpoint=viewpoint, organized_shape=shape)
    elif suffix in (".npy", ".npz"):
        import io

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
