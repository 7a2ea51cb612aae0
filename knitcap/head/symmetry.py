"""Step (b) of paper §III-A: the face's symmetry plane and the nose tip, after Spreeuwers (2011).

"We create a set of range images by projecting the reduced point cloud to a vertical plane which is
rotated in steps of one degree about the vertical axis through the center of mass of the points. To
find the symmetry plane, we calculate a symmetry measure for each rotation and each shift along the
horizontal axis of the range image. Then, for all local minima of the symmetry measure, Normalized
Cross Correlation based nose template matching is performed along the vertical mirror axis to find
an optimal symmetry plane / nose tip pair."

Range image for a rotation phi (the horizontal viewing direction d = (cos phi, sin phi, 0)): a grid of
``cell``-metre cells over (s, z), s = (p - m) . e with e = (-sin phi, cos phi, 0), each holding the
largest r = (p - m) . d of its points (the surface seen from direction d). The symmetry measure of a
mirror axis is the mean squared difference between mirrored cells, each difference clipped at
``clip`` metres, over the cells valid on both sides, relative to clip^2 (0 = perfectly symmetric,
1 = nothing matches); axes with too little overlap score 1. The nose template is a synthetic nose
range patch (a ridge rising towards the tip on a face curving back with radius 8 cm); its NCC with
the range image, over the cells valid in both, is computed along each candidate axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RangeImage:
    """A z-buffered range image: ``depth`` (rows from the top down, columns along +s, NaN empty),
    ``index`` of the point each cell holds (-1 empty), and the cell geometry."""

    depth: FloatArray
    index: NDArray[np.intp]
    phi: float
    center: FloatArray
    cell: float
    s0: float
    z_top: float

    def column_s(self, col: float) -> float:
        return self.s0 + (col + 0.5) * self.cell

    def row_z(self, row: float) -> float:
        return self.z_top - (row + 0.5) * self.cell


@dataclass(frozen=True)
class SymmetryResult:
    """The chosen symmetry plane (through ``plane_point`` with unit normal ``normal`` = u, the head's
    right) and nose tip, the face direction ``v`` (horizontal), and the scores."""

    nose_tip: FloatArray
    plane_point: FloatArray
    normal: FloatArray
    v: FloatArray
    phi: float
    measure: float
    ncc: float
    n_candidates: int

    @property
    def gamma(self) -> float:
        """The paper's gamma: the rotation about the vertical that turns +y into ``v``."""
        return math.atan2(-self.v[0], self.v[1])


def range_image(
    points: ArrayLike,
    phi: float,
    *,
    center: ArrayLike | None = None,
    cell: float = 0.003,
    half_width: float = 0.15,
) -> RangeImage:
    """Project points onto the vertical plane facing the horizontal direction at angle ``phi``
    (paper §III-A, Fig. 2(a)); each cell keeps its frontmost point."""
    p = np.asarray(points, float)
    m = p.mean(axis=0) if center is None else np.asarray(center, float)
    d = np.array([math.cos(phi), math.sin(phi), 0.0])
    e = np.array([-math.sin(phi), math.cos(phi), 0.0])
    q = p - m
    s = q @ e
    r = q @ d
    z_top = float(p[:, 2].max()) + 1e-9
    ncol = math.ceil(2 * half_width / cell)
    nrow = math.ceil((z_top - p[:, 2].min()) / cell) + 1
    col = np.floor((s + half_width) / cell).astype(np.intp)
    row = np.floor((z_top - p[:, 2]) / cell).astype(np.intp)
    ok = (col >= 0) & (col < ncol) & (row >= 0) & (row < nrow)
    idx = np.flatnonzero(ok)
    flat = row[idx] * ncol + col[idx]
    depth = np.full(nrow * ncol, -np.inf)
    np.maximum.at(depth, flat, r[idx])
    index = np.full(nrow * ncol, -1, dtype=np.intp)
    winner = r[idx] == depth[flat]
    index[flat[winner]] = idx[winner]
    depth[~np.isfinite(depth)] = np.nan
    return RangeImage(
        depth.reshape(nrow, ncol), index.reshape(nrow, ncol), float(phi), m, cell, -half_width, z_top
    )


def symmetry_measure(
    depth: ArrayLike, axes: ArrayLike, *, max_offset: int = 25, clip: float = 0.01, min_overlap: float = 0.2
) -> FloatArray:
    """The symmetry measure (0 symmetric .. 1 not) of a range image for mirror axes at the
    half-column positions ``axes`` (an axis q lies at column q / 2, so odd q fall between columns;
    column x is centred at s0 + (x + 1/2) cell)."""
    img = np.asarray(depth, float)
    q = np.asarray(axes, dtype=np.intp)
    ncol = img.shape[1]
    k = np.arange(1, max_offset + 1)
    right = q[:, None] // 2 + k[None, :]
    left = q[:, None] - right
    inb = (left >= 0) & (right < ncol)
    lc = np.clip(left, 0, ncol - 1)
    rc = np.clip(right, 0, ncol - 1)
    a = img[:, lc]  # (rows, Q, K)
    b = img[:, rc]
    both = np.isfinite(a) & np.isfinite(b) & inb[None]
    diff = np.where(both, np.minimum(np.abs(a - b), clip), 0.0)
    n = both.sum(axis=(0, 2))
    total = np.isfinite(img).sum()
    # overlap relative to the cells of the image within the band the axes compare
    measure = np.where(n > 0, (diff**2).sum(axis=(0, 2)) / np.maximum(n, 1) / clip**2, 1.0)
    need = max(30.0, min_overlap * total / 2)
    return np.where(n >= need, measure, 1.0)


def nose_template(
    cell: float = 0.003, height: float = 0.02, face_radius: float = 0.08, eyes: bool = True
) -> FloatArray:
    """A synthetic nose range patch (Fig. 2(b)): rows from the top down, values are depths towards
    the viewer (metres). A ridge rising over 36 mm from the bridge to the tip and falling off below
    it, on a face curving back with radius ``face_radius``; with ``eyes``, the two eye sockets
    (8 mm deep, 33 mm either side of the ridge, 35 mm above the tip), which no ear or other bump has.
    The tip sits at row :func:`template_tip_row`, the centre column."""
    rows = round((0.05 if eyes else 0.036) / cell) + round(0.02 / cell) + 1
    cols = (round((0.072 if eyes else 0.042) / cell) // 2) * 2 + 1
    tip_row = template_tip_row(cell, eyes)
    t = (np.arange(rows) - tip_row) * cell  # metres below the tip (> 0 below)
    s = (np.arange(cols) - cols // 2) * cell
    tt, ss = np.meshgrid(t, s, indexing="ij")
    above = np.clip(-tt / 0.036, 0.0, 1.0)
    ridge = np.where(tt <= 0, height * (1.0 - above), height * np.exp(-0.5 * (tt / 0.006) ** 2))
    width = np.where(tt <= 0, 0.006 + 0.006 * (1.0 - above), 0.012)
    out = ridge * np.exp(-0.5 * (ss / width) ** 2) - ss**2 / (2 * face_radius)
    if eyes:
        for side in (-1.0, 1.0):
            out -= 0.008 * np.exp(-0.5 * (((ss - side * 0.033) / 0.012) ** 2 + ((tt + 0.035) / 0.012) ** 2))
    return out


def template_tip_row(cell: float = 0.003, eyes: bool = True) -> int:
    """The row of the nose tip in :func:`nose_template`."""
    return round((0.05 if eyes else 0.036) / cell)


def _masked_ncc(windows: FloatArray, template: FloatArray, min_valid: float = 0.6) -> FloatArray:
    """NCC of each window (n, h, w; NaN = empty) with ``template`` over the cells valid in both."""
    valid = np.isfinite(windows)
    cnt = valid.sum(axis=(1, 2))
    w = np.where(valid, windows, 0.0)
    t = np.broadcast_to(template, windows.shape)
    tv = np.where(valid, t, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mw = w.sum(axis=(1, 2)) / cnt
        mt = tv.sum(axis=(1, 2)) / cnt
        dw = np.where(valid, w - mw[:, None, None], 0.0)
        dt = np.where(valid, tv - mt[:, None, None], 0.0)
        num = (dw * dt).sum(axis=(1, 2))
        den = np.sqrt((dw**2).sum(axis=(1, 2)) * (dt**2).sum(axis=(1, 2)))
        ncc = num / den
    return np.where((cnt >= min_valid * template.size) & (den > 0), ncc, -1.0)


def nose_along_axis(img: RangeImage, q: int, template: FloatArray, tip_row: int) -> tuple[float, int]:
    """Best NCC of the nose template centred on the mirror axis (half-column q), and its row."""
    from numpy.lib.stride_tricks import sliding_window_view

    th, tw = template.shape
    c0 = q // 2 - tw // 2
    if c0 < 0 or c0 + tw > img.depth.shape[1] or img.depth.shape[0] < th:
        return -1.0, -1
    strip = img.depth[:, c0 : c0 + tw]
    if q % 2:  # axis between two columns: average the two mirrored placements
        strip = 0.5 * (strip + img.depth[:, c0 + 1 : c0 + 1 + tw])
    windows = sliding_window_view(strip, (th, tw))[:, 0]
    ncc = _masked_ncc(windows, template)
    best = int(np.argmax(ncc))
    return float(ncc[best]), best + tip_row


@dataclass(frozen=True)
class AxisCandidate:
    """A local minimum of the symmetry measure: its measure, rotation phi (the horizontal viewing
    direction (cos phi, sin phi, 0)), mirror axis (half-column ``q``) and the range image."""

    measure: float
    phi: float
    q: int
    image: RangeImage

    @property
    def s_axis(self) -> float:
        """The mirror axis's offset along e = (-sin phi, cos phi, 0) from the centroid, metres:
        half-column q mirrors column q // 2 + k onto q - (q // 2 + k), so it lies at column
        q / 2, whose centre is at s0 + (q / 2 + 1/2) cell (:meth:`RangeImage.column_s`).
        (Until this version the half cell was missing: every axis, nose tip and symmetry plane
        lay 1.5 mm to the side of the mirror axis the measure had found.)"""
        return self.image.column_s(self.q / 2.0)

    @property
    def d(self) -> FloatArray:
        return np.array([math.cos(self.phi), math.sin(self.phi), 0.0])

    @property
    def e(self) -> FloatArray:
        return np.array([-math.sin(self.phi), math.cos(self.phi), 0.0])


def symmetry_candidates(
    points: ArrayLike,
    toward: ArrayLike,
    *,
    step_deg: float = 1.0,
    search_deg: float = 100.0,
    cell: float = 0.003,
    max_axis_offset: float = 0.06,
    n_minima: int = 6,
    coarse_factor: int = 3,
) -> list[AxisCandidate]:
    """The best ``n_minima`` local minima of the symmetry measure over rotations within
    ``search_deg`` of the horizontal direction from the points' centroid to ``toward`` (the
    camera), and mirror-axis shifts within ``max_axis_offset`` (paper §III-A after Spreeuwers).
    Rotations are searched at ``coarse_factor`` times ``step_deg`` first and then at ``step_deg``
    around each coarse minimum. Sorted by the measure, best first."""
    from scipy import ndimage

    p = np.asarray(points, float)
    m = p.mean(axis=0)
    to_cam = np.asarray(toward, float) - m
    phi_cam = math.atan2(to_cam[1], to_cam[0])
    half_width = 0.15
    ncol = math.ceil(2 * half_width / cell)
    span = round(max_axis_offset / cell * 2)
    qs = np.arange(ncol - span, ncol + span + 1)  # half-column ncol - 1 is s = 0
    coarse = max(1, int(coarse_factor))
    n_steps = round(search_deg / step_deg)
    offsets = np.arange(-n_steps, n_steps + 1)
    c_off = offsets[::coarse]
    c_q = qs[::2]
    meas_c = np.empty((len(c_off), len(c_q)))
    images: dict[int, RangeImage] = {}  # by the rotation's step k: the fine search meets coarse ones

    def image_at(k: int) -> RangeImage:
        if k not in images:
            phi_k = phi_cam + math.radians(step_deg * k)
            images[k] = range_image(p, phi_k, center=m, cell=cell, half_width=half_width)
        return images[k]

    for i, k in enumerate(c_off):
        meas_c[i] = symmetry_measure(image_at(int(k)).depth, c_q)
    wrap = "wrap" if 2 * search_deg >= 359.0 else "nearest"
    local = (meas_c == ndimage.minimum_filter(meas_c, size=(3, 3), mode=wrap)) & (meas_c < 1.0)
    cand_c = np.argwhere(local)
    if len(cand_c) == 0:
        raise KnitcapError(
            "no symmetry plane found: the head region shows no mirror-symmetric shape (not a head?)"
        )
    cand_c = cand_c[np.argsort(meas_c[cand_c[:, 0], cand_c[:, 1]], kind="stable")][:n_minima]
    out = []
    for i, j in cand_c:
        best_c: AxisCandidate | None = None
        for k in range(int(c_off[i]) - coarse + 1, int(c_off[i]) + coarse):
            phi = phi_cam + math.radians(step_deg * k)
            img = image_at(k)
            q_loc = np.arange(int(c_q[j]) - 3, int(c_q[j]) + 4)
            mm = symmetry_measure(img.depth, q_loc)
            jj = int(np.argmin(mm))
            if best_c is None or mm[jj] < best_c.measure:
                best_c = AxisCandidate(float(mm[jj]), phi, int(q_loc[jj]), img)
        assert best_c is not None
        out.append(best_c)
    return sorted(out, key=lambda c: c.measure)


def nose_on_axis(points: ArrayLike, cand: AxisCandidate, row: int) -> FloatArray:
    """The nose tip for a matched ``row`` on a candidate's axis: the frontmost point near the axis
    within a centimetre of the row's height."""
    p = np.asarray(points, float)
    img = cand.image
    rel = p - img.center
    z_row = img.row_z(row)
    s = rel @ cand.e
    near = (np.abs(s - cand.s_axis) < 1.5 * img.cell) & (np.abs(p[:, 2] - z_row) < 0.012)
    if not np.any(near):
        near = (np.abs(s - cand.s_axis) < 3 * img.cell) & (np.abs(p[:, 2] - z_row) < 0.02)
    if not np.any(near):
        raise KnitcapError("no nose found: no points on the symmetry axis at the matched height")
    k = np.flatnonzero(near)[np.argmax(rel[near] @ cand.d)]
    return p[k].copy()


def face_angle_deg(direction: ArrayLike, toward: ArrayLike, origin: ArrayLike) -> float:
    """The horizontal angle (degrees) between a face direction and the direction from ``origin``
    to ``toward`` (the camera)."""
    d = np.asarray(direction, float)
    t = np.asarray(toward, float) - np.asarray(origin, float)
    t = np.array([t[0], t[1], 0.0])
    d = np.array([d[0], d[1], 0.0])
    den = max(float(np.linalg.norm(t) * np.linalg.norm(d)), 1e-12)
    return math.degrees(math.acos(float(np.clip(d @ t / den, -1.0, 1.0))))


def find_symmetry_and_nose(
    points: ArrayLike,
    viewpoint: ArrayLike,
    *,
    step_deg: float = 1.0,
    search_deg: float = 100.0,
    cell: float = 0.003,
    max_axis_offset: float = 0.06,
    n_minima: int = 6,
    min_ncc: float = 0.83,
    coarse_factor: int = 3,
    max_face_angle_deg: float = 75.0,
) -> SymmetryResult:
    """The paper's method alone (§III-A after Spreeuwers): the symmetry minima of
    :func:`symmetry_candidates`, the one whose axis matches the nose template best, refused below
    ``min_ncc``. The default ``min_ncc`` separated faces within +-20 degrees (0.84-0.96) from heads
    turned away (0.71-0.82) on the mannequin and the scan: a thin margin, and a face unlike the
    template is refused too (docs/head-model.md); :func:`knitcap.head.face.find_face` is what the
    pipeline uses. Raises :class:`KnitcapError` when no nose is found or the face is turned away
    from the camera by more than ``max_face_angle_deg``."""
    p = np.asarray(points, float)
    cands = symmetry_candidates(
        p, viewpoint, step_deg=step_deg, search_deg=search_deg, cell=cell, max_axis_offset=max_axis_offset,
        n_minima=n_minima, coarse_factor=coarse_factor,
    )  # fmt: skip
    template = nose_template(cell)
    scored = [(*nose_along_axis(c.image, c.q, template, template_tip_row(cell)), c) for c in cands]
    ncc, row, cand = max(scored, key=lambda x: x[0])
    if ncc < min_ncc:
        raise KnitcapError(
            f"no face found: the best nose-template match is {ncc:.2f} < {min_ncc:.2f} (is the head turned "
            "away, with less than half of the face visible to the camera?)"
        )
    nose = nose_on_axis(p, cand, row)
    angle = face_angle_deg(cand.d, viewpoint, p.mean(axis=0))
    if angle > max_face_angle_deg:
        raise KnitcapError(
            f"the face is turned {angle:.0f} degrees away from the camera "
            f"(more than {max_face_angle_deg:.0f}): less than half of it is visible"
        )
    point = cand.image.center + cand.s_axis * cand.e
    point[2] = nose[2]
    return SymmetryResult(nose_tip=nose, plane_point=point, normal=-cand.e, v=cand.d, phi=cand.phi,
                          measure=cand.measure, ncc=float(ncc), n_candidates=len(cands))  # fmt: skip
