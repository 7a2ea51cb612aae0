"""The head's outline in the depth image: where the camera's rays touch the head (issue 14, item 3).

From one view the back of the head is never seen, and the visible points do not say how long it is:
on the tuning population, a spheroid 4-13 mm too long at the back fits the visible upper-head points
*better* (RMSD 2.4 mm) than the head's best spheroid does (2.8 mm), and fitting the best spheroid to
the true upper surface from the same initial ellipsoid gives a ratio of 1.00-1.03: the face, the tilt
and the paper's parametrisation are right, the missing part is what the points cannot say.

What the camera does say about the back is its outline. A head pixel on the outline (a pixel of the
head beside one through which the camera saw past the head: no reading, or a reading far behind) is
a ray that *grazes* the head: it meets the head's surface at that pixel and nowhere in front of it.
The head's spheroid must touch that ray there, neither cross it (a spheroid too long at the back
overhangs the top-back outline, the place from which, 45 degrees above, the rays pass on into empty
space) nor fall short of it. For each such ray :meth:`Outline.tangency` measures, in closed form, how
far the candidate ellipsoid is from touching it: the point of the ray nearest the ellipsoid's centre
in the ellipsoid's scaled coordinates has scaled radius s; the signed gap is |q| (1 - 1/s) (m, q that
point): positive when the ray misses the ellipsoid, negative when it crosses it, zero when it is
tangent, and counted only when that point lies in the ellipsoid's upper back quarter: above the
centre (below it the head goes on into the neck, which the spheroid does not model) and behind it
(the front half is seen, its points place it; there the outline only adds the sensor's rim errors:
counting the front half too shrank a by a median 2.3 mm on the d435, whose second imager loses one
side's rim). The refinement (:mod:`knitcap.head.refine`)
adds ``weight`` times the mean squared gap (each gap clipped to +-:data:`OUTLINE_CAP`) to the mean
squared point distance, so that the term is the same whatever the sensor's resolution;
:data:`OUTLINE_WEIGHT` was chosen on the tuning population
(docs/results/head-fit-population.md), never on the reported one.

Clouds that are not an image (an n x 3 PLY, a fused or stitched cloud) are projected into a virtual
pinhole image at the viewpoint, looking at the head, whose pixel is the head points' median angular
spacing (:func:`virtual_image`; the nearest point wins a pixel): the outline is then found the same
way. What stays assumed: the measured outline is the head's. A sensor that loses the head's rim (at
grazing incidence, or where the second imager of a stereo camera cannot see it) moves it inward by
about a pixel; hair standing off the head moves it outward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.geometry.rays import nearest_on_rays_parts

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Weight of the outline's mean squared gap against the upper-head points' mean squared distance.
#: Chosen on the tuning population against 0.25 (and 0.0625, tried when the whole upper half counted;
#: docs/head-model.md).
OUTLINE_WEIGHT = 0.125
#: Each ray's gap is clipped to +-this (m) before it is squared: a ray that crosses the spheroid
#: by more than 2 cm is not the head's outline but the floor of a notch that lost data bites into
#: the head (on the reported population's worst fit, rs06 d435, a quarter of the counted rays
#: crossed the head's best spheroid by 38-50 mm: ratio 3.59, 1.17 with the cap). Chosen on the
#: tuning population, where 2 cm changed no median by more than 0.004 (1 cm and 5 mm were worse: a
#: capped ray no longer holds back a spheroid that overhangs it).
OUTLINE_CAP = 0.02
#: A reading this much (m) further than the head's centroid is background seen past the head.
BEHIND = 0.05
#: The head's image region is closed by this many pixels before its border is taken: a sensor's
#: lost data (a hole of up to 12 px radius at the rim) cuts notches into the outline, whose floors
#: would pass for the outline and shrink the fit (as :mod:`knitcap.head.no_return` found).
CLOSE_PX = 20
#: At most this many outline rays (a seeded subsample).
MAX_RAYS = 600


@dataclass(frozen=True)
class Outline:
    """Rays from ``origin`` (the camera) through ``ends``: head points on the head's outline.
    ``sin_rim``: sin of the incidence at which the rays meet the head (1: they graze it; a sensor
    that stops returning at theta_max < 90 degrees makes its outline there, :mod:`knitcap.head.rim`)."""

    origin: FloatArray
    ends: FloatArray
    sin_rim: float = 1.0

    def __len__(self) -> int:
        return len(self.ends)

    def tangency(self, centers: FloatArray, rots: FloatArray, axes: FloatArray) -> FloatArray:
        """Signed gap (m) between each candidate ellipsoid (k centres, rotations head->world and
        semi-axes) and each ray (m): (k, m); > 0 the ray misses the ellipsoid, < 0 it crosses it; 0
        where the ray's point nearest the centre (in scaled coordinates) is not in the upper back
        quarter (local z >= 0: above the centre; local y <= 0: behind it, away from the face).
        With a rim (``sin_rim`` < 1) the gap is |q| (1 - sin_rim / s), zero where the ray passes
        at scaled radius sin_rim: for a sphere of radius R, the ray's distance from the centre minus
        R sin(theta_max), zero where it meets the sphere at incidence theta_max."""
        d = self.ends - self.origin
        _, q, s, _ = nearest_on_rays_parts(
            self.origin, d / np.linalg.norm(d, axis=1, keepdims=True), centers, rots, axes
        )
        gap = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) * (1.0 - self.sin_rim / np.maximum(s, 1e-9))
        return np.where((q[2] >= 0.0) & (q[1] <= 0.0), gap, 0.0)


def virtual_image(
    points: ArrayLike, viewpoint: ArrayLike, look_at: ArrayLike, *, pitch: float | None = None
) -> tuple[IntArray, tuple[int, int], IntArray]:
    """A pinhole image at ``viewpoint`` looking at ``look_at`` of an unorganised cloud: the flat
    pixel of each point that wins its pixel (the nearest), the image's shape, and those points'
    indices. ``pitch``: the pixel's angle (rad); default the median angular spacing of the points
    within 0.15 m of ``look_at`` (their nearest neighbours, seen from the viewpoint)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, float)
    vp = np.asarray(viewpoint, float)
    z = np.asarray(look_at, float) - vp
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    rel = (p - vp) @ np.stack([x, y, z], axis=1)
    front = rel[:, 2] > 1e-6
    u = np.full(len(p), np.nan)
    v = np.full(len(p), np.nan)
    u[front] = rel[front, 0] / rel[front, 2]
    v[front] = rel[front, 1] / rel[front, 2]
    if pitch is None:
        near = front & (np.linalg.norm(p - np.asarray(look_at, float), axis=1) < 0.15)
        uv = np.stack([u[near], v[near]], axis=1)
        if len(uv) < 10:
            raise ValueError("too few points near the head to make an image of the cloud")
        dist, _ = cKDTree(uv).query(uv, k=2)
        pitch = float(np.median(dist[:, 1]))
    pitch = max(float(pitch), 1e-5)
    half = 0.6  # +-31 degrees around the head: its outline and the band beyond it
    inside = front & (np.abs(u) < half) & (np.abs(v) < half)
    n_side = int(np.ceil(2 * half / pitch)) + 1
    col = np.floor((u[inside] + half) / pitch).astype(np.int64)
    row = np.floor((v[inside] + half) / pitch).astype(np.int64)
    flat = row * n_side + col
    idx = np.flatnonzero(inside)
    rng_ = rel[inside, 2]
    order = np.lexsort((rng_, flat))  # by pixel, nearest first
    flat, idx = flat[order], idx[order]
    first = np.ones(len(flat), bool)
    first[1:] = flat[1:] != flat[:-1]
    return flat[first], (n_side, n_side), idx[first]


def outline_rays(
    points: ArrayLike,
    head_index: ArrayLike,
    viewpoint: ArrayLike,
    *,
    pixels: ArrayLike | None = None,
    shape: tuple[int, int] | None = None,
    close_px: int = CLOSE_PX,
    ring_px: int = 2,
    max_rays: int = MAX_RAYS,
    rng: np.random.Generator | None = None,
) -> Outline:
    """The head's outline rays (see the module docstring). ``points`` (n x 3, fitting frame) with
    ``pixels`` (their flat indices in the ``shape`` image) for an organised cloud; without them the
    cloud is projected into :func:`virtual_image`. The head's image region is its pixels closed by
    ``close_px`` with its holes filled (lost data inside the head is not an outline); an outline
    pixel is a head pixel on that region's border with, within ``ring_px`` outside the region, a
    pixel without a reading or with one at least :data:`BEHIND` beyond the head's centroid (the cut
    at the neck, beside the neck's own points, is not an outline). A seeded subsample of at most
    ``max_rays``."""
    from scipy import ndimage

    p = np.asarray(points, float)
    vp = np.asarray(viewpoint, float)
    head_index = np.asarray(head_index, np.int64)
    centroid = p[head_index].mean(axis=0)
    if pixels is None or shape is None:
        try:
            pix, shape, sel = virtual_image(p, vp, centroid)
        except ValueError:
            return Outline(vp.copy(), np.zeros((0, 3)))
    else:
        pix = np.asarray(pixels, np.int64)
        sel = np.arange(len(p))
    is_head = np.zeros(len(p), bool)
    is_head[head_index] = True
    valid = np.zeros(shape, bool)
    valid.flat[pix] = True
    index = np.full(shape, -1, np.int64)
    index.flat[pix] = sel
    head = np.zeros(shape, bool)
    head.flat[pix[is_head[sel]]] = True
    if not head.any():
        return Outline(vp.copy(), np.zeros((0, 3)))
    # the work is done in the head's bounding box, grown by what the morphology reaches
    hr, hc = np.nonzero(head)
    pad = close_px + ring_px + 2
    r0, r1 = max(int(hr.min()) - pad, 0), min(int(hr.max()) + pad + 1, shape[0])
    c0, c1 = max(int(hc.min()) - pad, 0), min(int(hc.max()) + pad + 1, shape[1])
    head, valid, index = head[r0:r1, c0:c1], valid[r0:r1, c0:c1], index[r0:r1, c0:c1]
    far = np.zeros(head.shape, bool)
    ok = index >= 0
    far[ok] = np.linalg.norm(p[index[ok]] - vp, axis=1) > np.linalg.norm(centroid - vp) + BEHIND
    region = ndimage.binary_closing(head, iterations=close_px, border_value=0) | head
    region = ndimage.binary_fill_holes(region)
    ring = ndimage.binary_dilation(region, iterations=ring_px) & ~region
    past = ring & (~valid | far)
    border = region & ~ndimage.binary_erosion(region, border_value=1) & head
    on_outline = border & ndimage.binary_dilation(past, iterations=ring_px)
    k = index[on_outline]
    k = k[k >= 0]
    if len(k) > max_rays:
        g = rng if rng is not None else np.random.default_rng(0)
        k = k[np.sort(g.choice(len(k), size=max_rays, replace=False))]
    return Outline(vp.copy(), p[k])
