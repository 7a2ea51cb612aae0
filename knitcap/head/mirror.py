"""The chosen face's symmetry plane turned about the skull's centre by mirroring the nose region
(after :mod:`knitcap.head.face`).

The paper's symmetry measure (:mod:`knitcap.head.symmetry`, §III-A after Spreeuwers) compares the
depths of mirrored columns of a range image over the whole head. Most of a head is close to a
sphere, and a sphere is mirror-symmetric about every plane through its centre: turning the plane
about a vertical line through the skull's centre changes the measure little, and only the nose and
the eyes tell the planes apart. On the population study's fits whose heading was more than
5 degrees off with the nose in the data, the plane found crossed the true one 7-9 cm behind the
nose tip (on the tuning population, where it was more than 2 degrees off: median 8.3 cm, 10th-90th
percentile 6.1-12.2 cm) and missed the nose's ridge by 8-14 mm (docs/results/head-fit-population.md,
"The symmetry plane turned about the skull's centre").

This step keeps the face the face finder chose and turns only its plane, about the vertical line
:data:`PIVOT` behind the nose tip on it (``C = tip - PIVOT d``, ``d = (cos phi, sin phi, 0)`` the
face direction): the turn ``delta`` within :data:`SPAN_DEG` (steps :data:`STEP_DEG`) whose plane
through ``C`` minimises the *trimmed mirror distance* of the face's points within :data:`RADIUS`
of the tip (the nose, the inner eye sockets, the upper lip),

    J = mean of the smallest TRIM share of min(|n . (M(p) - nn(M(p)))|, CLIP)^2,

where ``M`` mirrors a point across the plane, ``nn`` is its nearest neighbour among the face's
points and ``n`` that neighbour's surface normal (the least principal axis of its
:data:`NORMAL_NEIGHBOURS` nearest points). Only the mirror images that the camera would have seen
count (their mirrored normal within :data:`VISIBLE_DEG` of the ray to the camera): without that,
a plane turned toward the camera wins by giving more images of the near cheek a partner; and only
where the camera has a reading along the image's ray (within :data:`RAY_GAP`): a hole in the data
is no evidence against symmetry, a reading at another depth on that ray is (without this rule,
the holes of the population's heads turned 6 of the report population's planes by 10-12 degrees,
4 of them with the nose in the data). The
trimmed least squares are those of the Trimmed ICP (Chetverikov et al., "The Trimmed Iterative
Closest Point algorithm", ICPR 2002), applied to a point set and its own mirror image as in
Combes et al., "Automatic symmetry plane estimation of bilateral objects in point clouds"
(CVPR 2008). The chosen plane (delta = 0) is one of the turns searched: the result is never worse
than the start by ``J``, and among equal scores the smallest turn is kept. Deterministic: the
mirrored points and their partners are fixed strides of the face's points, no random draw.

The pivot, the radius and the trim were chosen on the tuning population (its 355 face fits, the
face planes' error against the truth; docs/results/head-fit-population.md), against a search over
both the turn and the shift of the plane (the same objective over 6-9 cm), which fixed the worst
planes but turned good ones by 3-8 degrees on the Kinect v1 and the D435. The search is one
vectorised evaluation of 49 planes x 200 mirrored points, about 10 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: The plane turns about the vertical line this far behind the nose tip on it (m): about the
#: skull's centre, where the paper's plane crossed the true one.
PIVOT = 0.085
#: The face's points within this distance of the nose tip are mirrored (m).
RADIUS = 0.05
#: The share of the counted mirror images kept (the closest); the rest have no partner the camera
#: saw (the nose's shadow, a hole, noise).
TRIM = 0.8
#: Each mirror distance is clipped here before it is squared (m).
CLIP = 0.01
#: A mirror image counts only where the camera would have seen it: its mirrored surface normal
#: within this angle of the ray to the camera (degrees).
VISIBLE_DEG = 75.0
#: A mirror image counts only where the camera has a reading along its ray: some face point within
#: this angle (radians, about 3 pixels of a 640 x 480 camera) of the ray from the camera through
#: it. A hole in the data (dark hair, a specular patch, the sensor's own dropout) is no evidence
#: that the face is not symmetric there; a reading at another depth on that ray is.
RAY_GAP = 0.005
#: The neighbours whose principal axes give each point's surface normal.
NORMAL_NEIGHBOURS = 8
#: The most points mirrored, and the most points their partners are looked for among (fixed
#: strides of the face's points near the tip).
MAX_POINTS = 200
MAX_PARTNERS = 1500
#: The turns searched: within SPAN_DEG either way, in steps of STEP_DEG (degrees).
SPAN_DEG = 12.0
STEP_DEG = 0.5
#: Below this many points near the tip, or this many counted mirror images of a plane, the plane
#: is left as chosen (a plane with too few counts scores CLIP^2, the worst).
MIN_POINTS = 50
MIN_COUNTED = 20


@dataclass(frozen=True)
class MirrorPlane:
    """The refined plane: the horizontal angle ``phi`` of the face direction (cos phi, sin phi, 0),
    the plane's ``offset`` (m) along e = (-sin phi, cos phi, 0) from the nose tip it was searched
    about, the trimmed RMS mirror distance ``score`` (m) there and ``score_start`` at the chosen
    plane, and the number of face points near the tip it used (``n_points``, at most
    :data:`MAX_PARTNERS`; 0: too few, plane unchanged)."""

    phi: float
    offset: float
    score: float
    score_start: float
    n_points: int

    def to_dict(self, phi_start: float) -> dict[str, float | int | None]:
        """The record the head file keeps (lengths mm, the turn in degrees from ``phi_start``; the
        scores None where too few points were near the tip to score a plane)."""
        turn = (math.degrees(self.phi - phi_start) + 180.0) % 360.0 - 180.0

        def mm(x: float) -> float | None:
            return 1000 * x if math.isfinite(x) else None

        return {
            "turn_deg": turn,
            "shift_mm": 1000 * self.offset,
            "score_mm": mm(self.score),
            "score_start_mm": mm(self.score_start),
            "n_points": self.n_points,
        }


def surface_normals(points: FloatArray, tree: Any, k: int = NORMAL_NEIGHBOURS) -> FloatArray:
    """Unit normals of ``points`` (n x 3): the least principal axis of each point's ``k`` nearest
    neighbours (``tree``, a :class:`scipy.spatial.cKDTree` of ``points``); sign arbitrary."""
    _, idx = tree.query(points, k=min(k, len(points)))
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    return vec[:, :, 0]


@dataclass(frozen=True)
class _Mirrored:
    """The face's points near the tip (a stride) with their tree and normals, and those mirrored."""

    near: FloatArray
    tree: Any
    normal: FloatArray
    q: FloatArray
    nq: FloatArray
    #: the unit rays from the camera to the face's points about the tip (None: no camera known)
    rays: Any = None


def _stride(n: int, most: int) -> NDArray[np.intp]:
    return np.linspace(0, n - 1, min(most, n)).astype(np.intp)


def _prepare(
    points: FloatArray, tip: FloatArray, radius: float, max_points: int, viewpoint: FloatArray | None = None
) -> _Mirrored | None:
    from scipy.spatial import cKDTree

    dist = np.linalg.norm(points - tip, axis=1)
    near = points[dist < radius]
    near = near[_stride(len(near), MAX_PARTNERS)]
    if len(near) < 3:
        return None
    tree = cKDTree(near)
    normal = surface_normals(near, tree)
    pick = _stride(len(near), max_points)
    rays = None
    if viewpoint is not None:
        # the readings about the tip, a little beyond the radius (a mirror image leaves the ball
        # about the tip by up to twice the plane's distance from it): their directions from the camera
        seen = points[dist < radius + 0.04] - viewpoint
        rays = cKDTree(seen / np.linalg.norm(seen, axis=1, keepdims=True))
    return _Mirrored(near, tree, normal, near[pick], normal[pick], rays)


def _scores(
    m: _Mirrored,
    tip: FloatArray,
    ph: FloatArray,
    off: FloatArray,
    viewpoint: FloatArray | None,
    trim: float,
    clip: float,
    visible_deg: float,
) -> FloatArray:
    """J (m^2) of the planes (ph[i], off[i]), i = 0..P-1 (module docstring)."""
    q, nq = m.q, m.nq
    e = np.stack([-np.sin(ph), np.cos(ph), np.zeros_like(ph)], axis=1)  # (P, 3)
    gap = (q - tip) @ e.T - off[None, :]  # (m, P): each point's signed distance to each plane
    mirrored = (q[None, :, :] - 2.0 * gap.T[:, :, None] * e[:, None, :]).reshape(-1, 3)  # (P m, 3)
    dist, j = m.tree.query(mirrored, distance_upper_bound=clip)
    found = np.isfinite(dist)
    jj = np.where(found, j, 0)
    to_plane = np.abs(np.einsum("ij,ij->i", mirrored - m.near[jj], m.normal[jj]))
    dist = np.where(found, np.minimum(to_plane, clip), clip).reshape(len(ph), len(q))
    if viewpoint is not None:
        n_cam = np.where(((viewpoint - q) * nq).sum(axis=1, keepdims=True) < 0.0, -nq, nq)  # toward it
        n_mir = (n_cam[None, :, :] - 2.0 * (n_cam @ e.T).T[:, :, None] * e[:, None, :]).reshape(-1, 3)
        ray = viewpoint - mirrored
        cos = np.einsum("ij,ij->i", n_mir, ray) / np.linalg.norm(ray, axis=1)
        counted = cos > math.cos(math.radians(visible_deg))
        if m.rays is not None:  # and only where the camera has a reading along the image's ray
            gap, _ = m.rays.query(
                -ray / np.linalg.norm(ray, axis=1, keepdims=True), distance_upper_bound=RAY_GAP
            )
            counted &= np.isfinite(gap)
        counted = counted.reshape(len(ph), len(q))
    else:
        counted = np.ones(dist.shape, dtype=bool)
    n = counted.sum(axis=1)
    srt = np.sort(np.where(counted, dist, np.inf), axis=1)
    csum = np.cumsum(np.where(np.isfinite(srt), srt, 0.0) ** 2, axis=1)
    k = np.maximum(1, (trim * n).astype(np.intp))
    return np.where(n >= MIN_COUNTED, csum[np.arange(len(ph)), k - 1] / k, clip * clip)


def _setup(
    points: ArrayLike,
    tip: ArrayLike,
    viewpoint: ArrayLike | None,
    trim: float,
    clip: float,
    radius: float,
    max_points: int,
) -> tuple[FloatArray, FloatArray | None, _Mirrored | None]:
    """The parameters checked, and the tip, the camera and the prepared points as arrays."""
    if not (0.0 < trim <= 1.0):
        raise ValueError(f"trim must be in (0, 1], got {trim}")
    if not clip > 0.0:
        raise ValueError(f"clip must be > 0, got {clip}")
    t = np.asarray(tip, float)
    vp = None if viewpoint is None else np.asarray(viewpoint, float)
    return t, vp, _prepare(np.asarray(points, float), t, radius, max_points, vp)


def mirror_scores(
    points: ArrayLike,
    tip: ArrayLike,
    phis: ArrayLike,
    offsets: ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    trim: float = TRIM,
    clip: float = CLIP,
    visible_deg: float = VISIBLE_DEG,
    max_points: int = MAX_POINTS,
    radius: float = RADIUS,
) -> FloatArray:
    """The trimmed mean squared mirror distance J (m^2) of the planes ``(x - tip) . e = offset``,
    ``e = (-sin phi, cos phi, 0)``, one for each pair of ``phis`` and ``offsets`` (equal lengths),
    over the points within ``radius`` of ``tip``: each mirror image's distance to the tangent plane
    of its nearest face point, clipped at ``clip``; with ``viewpoint``, only the images whose
    mirrored normal lies within ``visible_deg`` of their ray to it count; the smallest ``trim``
    share of those counted is averaged (see the module docstring). ``clip^2`` (the worst) where
    fewer than :data:`MIN_COUNTED` count."""
    ph = np.atleast_1d(np.asarray(phis, float))
    off = np.atleast_1d(np.asarray(offsets, float))
    if ph.shape != off.shape:
        raise ValueError(f"one offset per angle: got {ph.shape} angles and {off.shape} offsets")
    t, vp, m = _setup(points, tip, viewpoint, trim, clip, radius, max_points)
    if m is None:
        return np.full(len(ph), clip * clip)
    return _scores(m, t, ph, off, vp, trim, clip, visible_deg)


def pivot_planes(
    tip: ArrayLike, phi: float, turns_deg: ArrayLike, pivot: float = PIVOT
) -> tuple[FloatArray, FloatArray]:
    """The planes through the vertical line ``pivot`` behind ``tip`` along (cos phi, sin phi, 0),
    turned by ``turns_deg``: their angles and their offsets from ``tip`` (as :func:`mirror_scores`
    takes them)."""
    t = np.asarray(tip, float)
    ph = phi + np.radians(np.asarray(turns_deg, float))
    centre = t - pivot * np.array([math.cos(phi), math.sin(phi), 0.0])
    e = np.stack([-np.sin(ph), np.cos(ph), np.zeros_like(ph)], axis=1)
    return ph, (centre - t) @ e.T


def refine_symmetry_plane(
    points: ArrayLike,
    tip: ArrayLike,
    phi: float,
    *,
    viewpoint: ArrayLike | None = None,
    pivot: float = PIVOT,
    trim: float = TRIM,
    clip: float = CLIP,
    visible_deg: float = VISIBLE_DEG,
    max_points: int = MAX_POINTS,
    radius: float = RADIUS,
    span_deg: float = SPAN_DEG,
    step_deg: float = STEP_DEG,
) -> MirrorPlane:
    """The plane through the vertical line ``pivot`` behind ``tip`` (along the face direction
    ``phi``), turned by at most ``span_deg``, that minimises the trimmed mirror distance of
    ``points`` (fitting frame, +z up) seen from ``viewpoint`` (None: every mirror image counts)
    (see the module docstring)."""
    if not (math.isfinite(step_deg) and step_deg > 0 and math.isfinite(span_deg) and span_deg >= 0):
        raise ValueError(f"the turns need a step > 0 and a span >= 0 (degrees), got {step_deg}, {span_deg}")
    t, vp, m = _setup(points, tip, viewpoint, trim, clip, radius, max_points)
    if m is None or len(m.near) < MIN_POINTS:
        return MirrorPlane(float(phi), 0.0, math.nan, math.nan, 0)
    k = math.floor(span_deg / step_deg + 1e-9)
    steps = np.arange(-k, k + 1)
    turns = step_deg * steps[np.argsort(np.abs(steps), kind="stable")]  # 0 first, then the smallest turns
    ph, off = pivot_planes(t, phi, turns, pivot)
    j = _scores(m, t, ph, off, vp, trim, clip, visible_deg)
    best = int(np.argmin(j))  # the first minimum: the smallest turn among equal scores
    start = float(j[0])
    if j[best] >= start:
        return MirrorPlane(float(phi), 0.0, math.sqrt(start), math.sqrt(start), len(m.near))
    return MirrorPlane(
        float(ph[best]), float(off[best]), math.sqrt(float(j[best])), math.sqrt(start), len(m.near)
    )
