"""The heads of the population study and their ground truth (issue 14, item 2).

A :class:`Subject` is a mesh in the mannequin convention (metres, face toward +y, +z up) standing on
a table, with its truth measured on the mesh itself, independent of any fit:

* ``upper``: area-weighted samples (seeded) of the head's surface 3 cm and more above the nose
  tip, the surface the cap covers and the fit is judged on;
* ``nose_tip`` and the face direction (+y), the symmetry plane x = 0;
* ``best``: the best oblate spheroid for that surface (least squares over the pose, a and b = c;
  Eberly distances), the model's own limit, and its RMSD.

Two kinds of heads: the procedural mannequin with its proportions drawn from
:class:`MannequinSpec` (:mod:`knitcap.head.mannequin`), and deformations of the LeePerrySmith scan
(:class:`ScanSpec`): anisotropic scaling, a hair layer on the crown and the back, a face smoothed
toward an average (Laplacian smoothing blended in), and holes where a sensor loses data (pixel
dropouts at render time, :attr:`ScanSpec.holes`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.studies.head_fit.cache import StudyCache, file_digest, spec_key

FloatArray = NDArray[np.float64]
#: The arrays a cached subject holds.
SUBJECT_ARRAYS = (
    "vertices",
    "faces",
    "upper",
    "nose_tip",
    "best_center",
    "best_rot",
    "best_axes",
    "best_rmsd",
)
TRUTH_SAMPLES = 6000
UPPER_CUT = 0.03
"""The truth surface starts this far above the nose tip (m)."""


@dataclass(frozen=True)
class MannequinSpec:
    """A procedural head: the proportions of :class:`knitcap.head.mannequin.MannequinShape`."""

    name: str
    a: float
    b: float
    c: float
    nose_protrusion: float
    nose_width: float
    face_depth: float
    chin: float
    forehead_slope: float
    holes: int = 0
    kind: str = "mannequin"


@dataclass(frozen=True)
class ScanSpec:
    """A deformed scan: scale factors (x breadth, y length, z height), hair thickness on the crown
    and back (m), face smoothing (0 = the scan's face, 1 = fully smoothed) and holes per frame."""

    name: str
    sx: float
    sy: float
    sz: float
    hair: float
    smooth: float
    holes: int = 0
    kind: str = "scan"


@dataclass
class Subject:
    """A head of the population with its truth (mesh frame)."""

    spec: MannequinSpec | ScanSpec
    mesh: Any
    upper: FloatArray
    nose_tip: FloatArray
    best: Ellipsoid
    best_rmsd: float
    key: str = ""

    @property
    def name(self) -> str:
        return self.spec.name

    def describe(self) -> dict[str, Any]:
        d = asdict(self.spec)
        d.update(
            best_a_mm=1000 * self.best.a, best_b_mm=1000 * self.best.b, best_rmsd_mm=1000 * self.best_rmsd
        )
        return d


def area_samples(mesh: Any, count: int, seed: int) -> FloatArray:
    """``count`` points uniform by area on ``mesh`` (seeded): a triangle drawn with probability
    proportional to its area, then a point uniform in it (the parallelogram's two halves folded
    onto one). The draw depends only on the surface, not on how the mesh lists it: each triangle's
    corners are put in lexicographic order of their coordinates, and the triangles in lexicographic
    order of their corners, before the draw. (The truth was drawn by ``trimesh.sample.sample_surface``
    over the faces in the mesh's order; the order of the faces ``Trimesh.split`` returns differs
    between trimesh versions, and a scan head's best spheroid RMSD moved by up to 0.09 mm, its
    ratios by up to 0.035, between two machines that rendered every frame the same.)"""
    tri = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces, np.intp)]  # (F, 3, 3)
    corners = np.lexsort((tri[:, :, 2], tri[:, :, 1], tri[:, :, 0]), axis=-1)
    tri = np.take_along_axis(tri, corners[:, :, None], axis=1)
    tri = tri[np.lexsort(tri.reshape(len(tri), 9).T[::-1])]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    cum = np.cumsum(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1))
    rng = np.random.default_rng(seed)
    face = np.minimum(np.searchsorted(cum, rng.random(count) * cum[-1], side="right"), len(tri) - 1)
    r = rng.random((count, 2))
    fold = r.sum(axis=1) > 1.0
    r[fold] = 1.0 - r[fold]
    return a[face] + r[:, :1] * (b[face] - a[face]) + r[:, 1:] * (c[face] - a[face])


def best_spheroid(points: FloatArray, start: Ellipsoid) -> tuple[Ellipsoid, float]:
    """The least-squares oblate spheroid (b = c) of ``points`` from ``start``."""
    from knitcap.studies.head_fit.paper import fit_best_spheroid

    return fit_best_spheroid(points, start)


def _truth(head_mesh: Any, nose: FloatArray, seed: int) -> tuple[FloatArray, Ellipsoid, float]:
    samples = area_samples(head_mesh, 4 * TRUTH_SAMPLES, seed)
    upper = samples[samples[:, 2] >= nose[2] + UPPER_CUT][:TRUTH_SAMPLES]
    start = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.1, 0.1])
    best, rmsd = best_spheroid(upper, start)
    return upper, best, rmsd


def mannequin_subject(spec: MannequinSpec, seed: int = 0) -> Subject:
    """The procedural head of ``spec`` on its base on a table."""
    import trimesh

    from knitcap.head.mannequin import MannequinShape, mannequin_parts

    shape = MannequinShape(
        semi_axes=(spec.a, spec.b, spec.c),
        nose_protrusion=spec.nose_protrusion,
        nose_width=spec.nose_width,
        face_depth=spec.face_depth,
        chin=spec.chin,
        forehead_slope=spec.forehead_slope,
    )
    parts = mannequin_parts(table=True, shape=shape, subdivisions=6)
    head = parts["head"]
    v = np.asarray(head.vertices)  # type: ignore[attr-defined]
    front = v[np.abs(v[:, 0]) < 0.01]
    nose = front[np.argmax(front[:, 1])].copy()
    upper, best, rmsd = _truth(head, nose, seed)
    mesh = trimesh.util.concatenate(list(parts.values()))
    return Subject(spec, mesh, upper, nose, best, rmsd)


def _scan_head(path: Any) -> Any:
    from knitcap.head.scene import load_mesh, prepare_mesh
    from knitcap.studies.head_fit.paper import SCAN_FRONT, SCAN_SCALE, SCAN_UP

    raw = load_mesh(path)
    return prepare_mesh(raw, scale=SCAN_SCALE, up=SCAN_UP, front=SCAN_FRONT, anchor="top")


def _smoothstep(x: FloatArray) -> FloatArray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def scan_subject(spec: ScanSpec, path: Any, seed: int = 0) -> Subject:
    """The LeePerrySmith scan deformed by ``spec``, on a table under the bust."""
    import trimesh

    mesh = _scan_head(path)
    v = np.asarray(mesh.vertices, float).copy()
    top = v[:, 2].max()
    head = v[:, 2] > top - 0.2
    nose0 = v[np.flatnonzero(head)[np.argmax(v[head, 1])]].copy()
    if spec.smooth > 0:
        smooth = mesh.copy()
        trimesh.smoothing.filter_laplacian(smooth, lamb=0.5, iterations=12)
        sv = np.asarray(smooth.vertices, float)
        # the face: the front 6 cm of the head between the chin and the brow
        w = _smoothstep((v[:, 1] - (nose0[1] - 0.06)) / 0.02) * _smoothstep(
            (v[:, 2] - (nose0[2] - 0.09)) / 0.02
        )
        w *= _smoothstep(((nose0[2] + 0.07) - v[:, 2]) / 0.02)
        v = v + spec.smooth * w[:, None] * (sv - v)
    if spec.hair > 0:
        normals = np.asarray(mesh.vertex_normals, float)
        # the crown and the back: above the ears (2 cm over the nose tip), behind the hairline
        up = _smoothstep((v[:, 2] - (nose0[2] + 0.02)) / 0.03)
        behind = _smoothstep(((nose0[1] - 0.05) - v[:, 1]) / 0.04) + _smoothstep(
            (v[:, 2] - (nose0[2] + 0.10)) / 0.03
        )
        v = v + spec.hair * (up * np.clip(behind, 0.0, 1.0))[:, None] * normals
    centre = np.array([0.0, 0.0, 0.0])
    v = centre + (v - centre) * np.array([spec.sx, spec.sy, spec.sz])
    deformed = trimesh.Trimesh(vertices=v, faces=np.asarray(mesh.faces), process=False)
    hv = v[v[:, 2] > v[:, 2].max() - 0.2]
    nose = hv[np.argmax(hv[:, 1])].copy()
    parts = deformed.split(only_watertight=False)
    outer = max(parts, key=lambda m: m.area) if len(parts) else deformed
    upper, best, rmsd = _truth(outer, nose, seed)
    table = trimesh.creation.box(extents=(1.0, 1.0, 0.03))
    table.apply_translation([0.0, 0.2, v[:, 2].min() - 0.015 + 0.002])
    return Subject(spec, trimesh.util.concatenate([deformed, table]), upper, nose, best, rmsd)


def build_subject(
    spec: MannequinSpec | ScanSpec, scan_path: Any, seed: int = 0, cache: StudyCache | None = None
) -> Subject:
    """The subject of a spec (a scan spec needs ``scan_path``), from ``cache`` when it holds it
    (:mod:`.cache`; the subject's key is then in ``Subject.key``)."""
    if isinstance(spec, MannequinSpec):
        source = ""
    elif scan_path is None or not Path(scan_path).is_file():
        raise KnitcapError(f"the scan deformation {spec.name} needs the head scan: no file at {scan_path}")
    else:
        source = file_digest(str(scan_path))
    key = spec_key(spec, seed, source)
    stored = None if cache is None else cache.load("subject", key, SUBJECT_ARRAYS)
    if stored is not None:
        import trimesh

        mesh = trimesh.Trimesh(vertices=stored["vertices"], faces=stored["faces"], process=False)
        best = Ellipsoid.from_rotation(stored["best_center"], stored["best_rot"], stored["best_axes"])
        return Subject(spec, mesh, stored["upper"], stored["nose_tip"], best, float(stored["best_rmsd"]), key)
    import trimesh

    subj = (
        mannequin_subject(spec, seed)
        if isinstance(spec, MannequinSpec)
        else scan_subject(spec, scan_path, seed)
    )
    subj.key = key
    # the mesh as the cache gives it back (no normals carried over from its parts), so that a cold
    # and a warm cache render the same frames
    v, f = np.asarray(subj.mesh.vertices, float), np.asarray(subj.mesh.faces, np.int64)
    subj.mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    if cache is not None:
        cache.store(
            "subject",
            key,
            {
                "vertices": v,
                "faces": f,
                "upper": subj.upper,
                "nose_tip": subj.nose_tip,
                "best_center": subj.best.center,
                "best_rot": subj.best.head2world,
                "best_axes": subj.best.semi_axes,
                "best_rmsd": np.array(subj.best_rmsd),
            },
        )
    return subj


def punch_holes(points: FloatArray, holes: int, rng: np.random.Generator, centre: FloatArray) -> FloatArray:
    """Drop ``holes`` discs of 4-12 px radius of an organised cloud (H, W, 3), centred on pixels
    within 12 cm of ``centre`` (the head): data a sensor loses (dark hair, specular skin)."""
    if holes <= 0:
        return points
    out = points.copy()
    ok = np.all(np.isfinite(out), axis=-1)
    near = ok & (np.linalg.norm(np.nan_to_num(out) - centre, axis=-1) < 0.12)
    idx = np.argwhere(near)
    if len(idx) == 0:
        return out
    for _ in range(holes):
        r0, c0 = idx[rng.integers(len(idx))]
        out = drop_disc(out, r0, c0, rng.uniform(4.0, 12.0))
    return out


def drop_disc(points: FloatArray, row: float, col: float, radius: float) -> FloatArray:
    """A copy of an organised cloud (H, W, 3) without the readings of the pixels within ``radius``
    pixels of (``row``, ``col``)."""
    h, w = points.shape[:2]
    vv, uu = np.ogrid[0:h, 0:w]
    out = points.copy()
    out[(vv - row) ** 2 + (uu - col) ** 2 <= radius * radius] = np.nan
    return out


def heading_error_deg(v_fit: FloatArray, v_true: FloatArray) -> float:
    """The horizontal angle between two face directions, degrees."""
    a = math.atan2(v_fit[1], v_fit[0]) - math.atan2(v_true[1], v_true[0])
    return abs(math.degrees((a + math.pi) % (2 * math.pi) - math.pi))


def tilt_error_deg(w_fit: FloatArray, head2world: FloatArray) -> float:
    """The fit's tilt error (paper §III-A's alpha against the truth), degrees: the angle of the fitted
    up axis ``w_fit`` (world) from the head's own up (+z of the mesh, which stands upright on the
    table) about the head's left-right axis, signed like alpha (positive: the fitted face tilted
    upwards, its up axis leaning back). ``head2world`` is the mesh's pose (its rotation is read)."""
    _, y, z = (np.asarray(head2world, float)[:3, :3].T @ np.asarray(w_fit, float)).tolist()
    return math.degrees(math.atan2(-y, z))
