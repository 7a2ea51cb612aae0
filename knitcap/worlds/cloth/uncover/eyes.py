"""The eyes, and how much of them the cap covers (§VIII).

The eye region is the procedural mannequin's eye sockets (:mod:`knitcap.head.mannequin`): the
directions from the head centre C within one standard deviation of the socket dents, azimuth
+-:data:`EYE_AZIMUTH` from +v (widths :data:`EYE_WIDTH_AZIMUTH`), elevation :data:`EYE_ELEVATION`
(width :data:`EYE_WIDTH_ELEVATION`) above the uv-plane, i.e. at the height of C, as on a human head
where the centre of the upper-head ellipsoid lies at eye level (eq. 1 puts the nose tip c / 3 below
it). The same directions are used on an ellipsoid head. Each direction gives one point on the head's
collider surface (the ellipsoid, or the convex pieces of a mesh head) with its outward normal
(:func:`eye_points`); the eyes are those of the *true* head.

An eye point is **covered** (:func:`covered_mask`) when the cap lies over it: the segment from
``cover_below`` under the surface to ``cover_gap`` above it along the outward normal crosses a cap
triangle, or the point lies within the cap's collision radius of a cap edge.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.worlds.cloth.head import HeadShape
from knitcap.worlds.cloth.model import CapMesh
from knitcap.worlds.cloth.uncover.params import UncoverParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The eye sockets of the procedural mannequin (``knitcap.head.mannequin._features``): the dents'
#: azimuth either side of +v, their elevation above the uv-plane and their standard deviations (rad).
EYE_AZIMUTH = 0.36
EYE_ELEVATION = 0.0
EYE_WIDTH_AZIMUTH = 0.13
EYE_WIDTH_ELEVATION = 0.09


def unique_edges(triangles: IntArray) -> IntArray:
    """The edges (sorted vertex pairs) of a triangle mesh, each once."""
    t = np.asarray(triangles, np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def eye_directions(points_per_eye: int) -> FloatArray:
    """Unit head-frame directions of both eye regions: a grid in the normalised ellipse of one
    standard deviation around each socket, about ``points_per_eye`` points an eye."""
    k = max(3, round(math.sqrt(points_per_eye * 4.0 / math.pi)))
    g = (np.arange(k) + 0.5) / k * 2.0 - 1.0
    gx, gy = np.meshgrid(g, g)
    inside = gx**2 + gy**2 <= 1.0
    gx, gy = gx[inside], gy[inside]
    dirs = []
    for side in (-1.0, 1.0):
        psi = side * EYE_AZIMUTH + gx * EYE_WIDTH_AZIMUTH
        eta = EYE_ELEVATION + gy * EYE_WIDTH_ELEVATION
        dirs.append(np.stack([np.sin(psi) * np.cos(eta), np.cos(psi) * np.cos(eta), np.sin(eta)], axis=1))
    return np.concatenate(dirs)


def ray_convex(pieces: tuple[FloatArray, ...], dirs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Where rays from the origin along ``dirs`` leave the union of convex ``pieces`` for the last
    time (the outermost surface), and the outward normals there."""
    from scipy.spatial import ConvexHull

    n = len(dirs)
    best_t = np.full(n, -np.inf)
    best_n = np.zeros((n, 3))
    for piece in pieces:
        eq = ConvexHull(np.asarray(piece, float)).equations  # a . x + b <= 0 inside
        a, b = eq[:, :3], eq[:, 3]
        ad = dirs @ a.T  # (n, faces)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -b[None, :] / ad
        t_out = np.where(ad > 1e-12, t, np.inf).min(axis=1)
        t_in = np.where(ad < -1e-12, t, -np.inf).max(axis=1)
        t_in = np.maximum(t_in, 0.0)
        # a ray parallel to a face outside it never enters the piece
        parallel_out = np.any((np.abs(ad) <= 1e-12) & (b[None, :] > 0), axis=1)
        hit = (t_in <= t_out) & np.isfinite(t_out) & ~parallel_out
        better = hit & (t_out > best_t)
        face = np.argmin(np.where(ad > 1e-12, t, np.inf), axis=1)
        best_t = np.where(better, t_out, best_t)
        best_n[better] = a[face[better]]
    if not np.all(np.isfinite(best_t)):
        raise KnitcapError("the head mesh does not surround its centre in the eye directions")
    return dirs * best_t[:, None], best_n / np.linalg.norm(best_n, axis=1, keepdims=True)


def eye_points(
    ellipsoid: Ellipsoid, shape: HeadShape, points_per_eye: int = 60
) -> tuple[FloatArray, FloatArray]:
    """Head-frame points of both eye regions on the head's collider surface and their outward unit
    normals (module docstring): on the ellipsoid for an ellipsoid head, on the outermost convex
    piece for a mesh head."""
    dirs = eye_directions(points_per_eye)
    if shape.kind == "ellipsoid":
        axes = np.asarray(ellipsoid.semi_axes, float)
        r = 1.0 / np.sqrt(np.sum((dirs / axes) ** 2, axis=1))
        pts = dirs * r[:, None]
        nrm = pts / axes**2
        return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return ray_convex(shape.pieces, dirs)


def segments_hit_triangles(
    start: FloatArray, end: FloatArray, tri: FloatArray, eps: float = 1e-12
) -> NDArray[np.bool_]:
    """For each segment start[i] -> end[i], does it cross any triangle tri[k] (k, 3, 3)?
    (Moeller-Trumbore, vectorised.)"""
    d = end - start  # (n, 3)
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]  # (k, 3)
    pvec = np.cross(d[:, None, :], e2[None, :, :])  # (n, k, 3)
    det = np.einsum("kj,nkj->nk", e1, pvec)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = start[:, None, :] - v0[None, :, :]
    uu = np.einsum("nkj,nkj->nk", tvec, pvec) * inv
    qvec = np.cross(tvec, e1[None, :, :])
    vv = np.einsum("nj,nkj->nk", d, qvec) * inv
    tt = np.einsum("kj,nkj->nk", e2, qvec) * inv
    hit = ok & (uu >= 0) & (vv >= 0) & (uu + vv <= 1) & (tt >= 0) & (tt <= 1)
    return np.any(hit, axis=1)


def near_edges(points: FloatArray, a: FloatArray, b: FloatArray, radius: float) -> NDArray[np.bool_]:
    """Which points lie within ``radius`` of one of the segments a[k] -> b[k]."""
    ab = b - a
    t = np.einsum("nkj,kj->nk", points[:, None, :] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    d2 = np.sum((points[:, None, :] - closest) ** 2, axis=2)
    return np.any(d2 <= radius * radius, axis=1)


def covered_mask(
    points: FloatArray,
    normals: FloatArray,
    cap: CapMesh,
    vertices_local: FloatArray,
    *,
    gap: float,
    below: float,
    radius: float,
) -> NDArray[np.bool_]:
    """Which head-frame ``points`` (outward ``normals``) the cap covers: the normal segment from
    ``below`` under to ``gap`` above the point crosses a cap triangle, or the point lies within
    ``radius`` (the cap's collision radius) of a cap edge."""
    tri = np.asarray(vertices_local, float)[np.asarray(cap.triangles)]
    hit = segments_hit_triangles(points - below * normals, points + gap * normals, tri)
    edges = unique_edges(cap.triangles)
    near = near_edges(points, vertices_local[edges[:, 0]], vertices_local[edges[:, 1]], radius)
    return hit | near


def eye_coverage(sim: Any, params: UncoverParams | None = None, data: Any = None) -> float:
    """The fraction of the eye region's points the cap covers now (module docstring), in the state
    of ``data`` (default: the simulation's own data), on the simulation's (true) head."""
    params = UncoverParams() if params is None else params
    d = sim.data if data is None else data
    pts, nrm = eye_points(sim.ellipsoid, sim.shape, params.points_per_eye)
    local = sim.ellipsoid.to_local(np.asarray(d.flexvert_xpos[: len(sim.layout.cap.points)], float))
    mask = covered_mask(
        pts,
        nrm,
        sim.layout.cap,
        local,
        gap=params.cover_gap,
        below=params.cover_below,
        radius=sim.params.cap_radius,
    )
    return float(np.mean(mask))
