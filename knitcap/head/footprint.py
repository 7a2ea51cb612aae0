"""How much each upper-head point counts in the refinement: the surface it stands for (issue 14, item 3).

A depth camera samples a surface by its pixels, not by its area. A pixel at range r whose ray meets
the surface at incidence theta (the angle between the ray and the surface's normal) covers an area
of r^2 / (f^2 cos theta) (f the focal length in pixels): a point on the head's rim, seen at 75
degrees, stands for four times the surface of a point on the forehead seen head-on. The paper's
objective, the plain mean of the points' squared distances, therefore fits the part of the head
the camera faces and undercounts the sides and the top, which are what the truth (the whole upper
head, area-weighted) and the unseen back depend on. :func:`footprint_weights` gives each point the
weight r^2 / max(cos theta, cos theta_max), normalised to a mean of 1, so that the weighted mean
squared distance estimates the area-weighted one over the surface the camera saw (the pixel's
solid angle is taken as constant: it varies by cos^3 of the angle off the optical axis, about 2 %
across a head near the image's centre);
theta_max (:data:`MAX_INCIDENCE_DEG`) bounds the weight at 1 / cos 80 deg = 5.8, where a noisy
normal would otherwise give a point any weight. The normal is the points' own (the smallest
principal axis of its 16 nearest head points); where the initial ellipsoid's normal faces the
camera more, that one is taken, so that a point off the surface (whose neighbours make a streak
along the ray) does not pass for a grazing one.

A time-of-flight camera mixes the depths of a pixel that straddles a depth edge (a *flying pixel*:
Lindner et al., ISVC 2010; libfreenect2 removes them with its edge-aware filter): the point lies
somewhere on the ray between the head's rim and the background. Weighted by its footprint it would
count as a grazing point of the head. :func:`flying_pixel_mask` finds them in an organised cloud as
the points whose range lies more than :data:`FLYING_JUMP` from both the nearest and the farthest
range of their 3 x 3 neighbourhood: a real rim pixel is at one end of its window, a mixed one in
the middle.

The face search (:func:`knitcap.head.face.find_face`) is hurt by what a depth jump leaves on its
far side: on a Kinect v2 frame of a scanned face the nose template's match on the right axis fell
from 0.9 (the same frames rendered without mixed pixels) to 0.3-0.7, and the face was refused. The
range image holds the largest range towards the viewer of each cell, so whatever lies between the
nose and the lip or cheek behind it (mixed pixels, and the far side of the jump) fills the fall the
template expects below and beside the tip. :func:`veil_mask` leaves those points out the way a laser
scanner's *veil* (shadow) filter does (ROS ``laser_filters``' ScanShadowsFilter, PCL's
``ShadowPoints``): a point goes when the segment to one of its 8 neighbours in the image runs within
:data:`VEIL_DEG` of its own viewing ray towards the camera, i.e. it is the far end of a jump more
than 19 times the pixels' spacing deep, which no surface the sensors measure could make (their
incidence limit is 75-80 degrees; a surface seen at 87 degrees would be needed). The near end, the
real edge of the nose or of the head, is kept. The face search runs on the head's points without
them (:func:`knitcap.head.pipeline.face_search_points`). The angle was chosen on the tuning
population (docs/head-model.md, "The face search without the veils"): cross-validated by head, faces
refused / wrong / turned-away heads accepted went 28 / 7 / 8 -> 26 / 7 / 8 (two folds) and
27 / 7 / 6 -> 25 / 7 / 3 (five), where 5 and 8 degrees did worse on one of the two.

Both were chosen on the tuning population (docs/results/head-fit-population.md, "The points'
footprints"): median ratio kinect1 / kinect2 / d435 1.152 / 1.118 / 1.168 unweighted, 1.116 /
1.141 / 1.152 with the weights alone (bounded at 80 degrees), 1.127 / 1.118 / 1.141 with the
weights bounded at 75 degrees and the flying pixels left out (kept); the worst fit of every sensor
improved (1.66 / 1.98 / 2.15 -> 1.60 / 1.69 / 2.02).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The incidence (degrees) beyond which a point's weight stops growing: 1 / cos 75 deg = 3.86.
MAX_INCIDENCE_DEG = 75.0
#: A point whose range lies this far (m) from both ends of its 3 x 3 window's ranges is a flying pixel.
FLYING_JUMP = 0.015
#: A point whose image neighbour lies within this angle (degrees) of its viewing ray, towards the
#: camera, is the far end of a veil (:func:`veil_mask`; chosen on the tuning population).
VEIL_DEG = 3.0
#: Neighbours of a point whose principal axes give its normal.
NORMAL_NEIGHBOURS = 16


def point_normals(points: ArrayLike, surface: ArrayLike, k: int = NORMAL_NEIGHBOURS) -> FloatArray:
    """Unit normals (n, 3, sign arbitrary) of ``points``: the smallest principal axis of each
    point's ``k`` nearest points of ``surface`` (m, 3)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, float)
    s = np.asarray(surface, float)
    k = min(k, len(s))
    _, nb = cKDTree(s).query(p, k=k)
    q = s[nb] - s[nb].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    return vec[:, :, 0]


def footprint_weights(
    points: ArrayLike,
    surface: ArrayLike,
    viewpoint: ArrayLike,
    ellipsoid: Ellipsoid,
    max_incidence_deg: float = MAX_INCIDENCE_DEG,
) -> FloatArray:
    """The weight of each of ``points`` (n, 3): its pixel's footprint r^2 / max(cos theta,
    cos ``max_incidence_deg``), cos theta the larger of the cosines of the incidence on the points'
    own normal (from ``surface``, :func:`point_normals`) and on ``ellipsoid``'s; mean 1."""
    p = np.asarray(points, float)
    ray = p - np.asarray(viewpoint, float)
    r = np.linalg.norm(ray, axis=1)
    ray = ray / np.maximum(r, 1e-12)[:, None]
    cos_own = np.abs(np.einsum("ij,ij->i", point_normals(p, surface), ray))
    cos_ell = np.abs(np.einsum("ij,ij->i", ellipsoid.normal(p), ray))
    cos = np.maximum(np.maximum(cos_own, cos_ell), math.cos(math.radians(max_incidence_deg)))
    w = r * r / cos
    return w / w.mean()


_Judged = tuple[FloatArray, IntArray, IntArray, IntArray, tuple[int, int, int, int], NDArray[np.bool_]]


def _judged(
    points: ArrayLike, pixels: ArrayLike, shape: tuple[int, int], subset: ArrayLike | None
) -> _Judged | None:
    """What a 3 x 3-window mask works on: the points, the indices judged (``subset`` or all), the
    pixels' rows and columns (flat ``pixels`` in an image of ``shape``), the judged pixels'
    bounding box grown by one pixel (r0, r1, c0, c1; end exclusive, inside the image) and which
    pixels lie in it (every judged window is inside); None when nothing is judged."""
    p = np.asarray(points, float)
    pix = np.asarray(pixels, np.int64)
    query = np.arange(len(p)) if subset is None else np.asarray(subset, np.int64)
    if len(query) == 0:
        return None
    row, col = np.divmod(pix, shape[1])
    r0, r1 = max(int(row[query].min()) - 1, 0), min(int(row[query].max()) + 2, shape[0])
    c0, c1 = max(int(col[query].min()) - 1, 0), min(int(col[query].max()) + 2, shape[1])
    return p, query, row, col, (r0, r1, c0, c1), (row >= r0) & (row < r1) & (col >= c0) & (col < c1)


def flying_pixel_mask(
    points: ArrayLike,
    pixels: ArrayLike,
    shape: tuple[int, int],
    viewpoint: ArrayLike,
    jump: float = FLYING_JUMP,
    subset: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """True for each of ``points`` (n, 3; at flat ``pixels`` of an image of ``shape``) whose range
    from ``viewpoint`` lies more than ``jump`` (m) from both the smallest and the largest range
    in its 3 x 3 neighbourhood (pixels without a reading left out). With ``subset`` (indices into
    ``points``), only those points are judged (the work is done in their bounding box): a mask of
    ``len(subset)``."""
    from scipy import ndimage

    judged = _judged(points, pixels, shape, subset)
    if judged is None:
        return np.zeros(0, bool)
    p, query, row, col, (r0, r1, c0, c1), box = judged
    crop = (r1 - r0, c1 - c0)
    flat = (row[box] - r0) * crop[1] + (col[box] - c0)
    rng_ = np.linalg.norm(p[box] - np.asarray(viewpoint, float), axis=1)
    near = np.full(crop, np.inf)
    near.flat[flat] = rng_
    far = np.full(crop, -np.inf)
    far.flat[flat] = rng_
    fp = np.ones((3, 3), bool)
    lo = ndimage.minimum_filter(near, footprint=fp, mode="constant", cval=np.inf)
    hi = ndimage.maximum_filter(far, footprint=fp, mode="constant", cval=-np.inf)
    qflat = (row[query] - r0) * crop[1] + (col[query] - c0)
    q_rng = near.flat[qflat]
    return ((q_rng - lo.flat[qflat]) > jump) & ((hi.flat[qflat] - q_rng) > jump)


def veil_mask(
    points: ArrayLike,
    pixels: ArrayLike,
    shape: tuple[int, int],
    viewpoint: ArrayLike,
    max_angle_deg: float = VEIL_DEG,
    subset: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """True for each of ``points`` (n, 3; at flat ``pixels`` of an image of ``shape``) that is the
    far end of a veil: the segment from it to one of its 8 image neighbours with a reading lies
    within ``max_angle_deg`` of its viewing ray from ``viewpoint`` and ends nearer the camera
    (module docstring). With ``subset`` (indices into ``points``), only those points are judged,
    against all their neighbours (the work is done in their bounding box): a mask of ``len(subset)``."""
    judged = _judged(points, pixels, shape, subset)
    if judged is None:
        return np.zeros(0, bool)
    p, query, row, col, (r0, r1, c0, c1), box = judged
    img = np.full((r1 - r0 + 2, c1 - c0 + 2, 3), np.nan)  # one empty cell around the box
    img[row[box] - r0 + 1, col[box] - c0 + 1] = p[box]
    qr, qc = row[query] - r0 + 1, col[query] - c0 + 1
    q = p[query]
    ray = q - np.asarray(viewpoint, float)
    ray /= np.maximum(np.linalg.norm(ray, axis=1), 1e-12)[:, None]
    cos_max = math.cos(math.radians(max_angle_deg))
    out = np.zeros(len(query), bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            seg = img[qr + dr, qc + dc] - q
            along = np.einsum("ij,ij->i", seg, ray)
            length = np.linalg.norm(seg, axis=1)
            with np.errstate(invalid="ignore"):
                veil = (along < -cos_max * length) & (length > 0)
            out |= veil  # NaN (no reading) compares False
    return out
