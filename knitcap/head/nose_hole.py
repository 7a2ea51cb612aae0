"""Is the nose in a hole of the data? The check once the face is found (issue 14, item 1).

A sensor loses data on dark or specular skin, on glasses, at the edge of a shadow: holes in the
image, some of them over the face. Where one lies over the nose, the face finder has no nose to
find. It takes the hole's edge, the lips or the brow, and its cues judge what is there, not what is
missing: on the three report populations 21 faces were accepted with no reading within 1 cm of the
true nose tip, and 15 of them had the tip found more than 10 mm off, among them every seed's worst
(46.9 mm and 27.5 degrees, confidence 0.85), against 4 of the 3,797 faces with 10 or more readings
there (docs/results/head-fit-population.md, "Noses the sensor did not see").

What the camera did not see can be read off its image. The nose tip found is the foremost point of
the face's profile that the camera saw. Along the ray of a pixel without a reading the camera saw
nothing, so any point on it may be surface. The check crosses the rays of the holes' pixels with
the face's symmetry plane (a nose lies on it) and measures how far ahead of the tip found, along
the face's direction and within :data:`HEIGHT_BAND` of its height, such a hidden point of the plane
lies: ``hidden_ahead``. A nose stands 10-30 mm out of the face. Where a hidden point lies more than
:data:`MAX_HIDDEN_AHEAD` ahead of the tip found (and no more than :data:`AHEAD_REACH`: further out
is air in front of the face, not a nose), a nose could stand there unseen. Every fit records what
the check found (the head file's ``face.nose_hole``) and ``fit-head`` warns;
``fit_head(..., refuse_hidden_nose=True)`` (``fit-head --refuse-hidden-nose``) refuses such a face
with a line that says so, unless ``face_toward`` gives the user's word that the face is there. The
refusal is not the default: on the three report populations it refused 30 faces, of which only 8
had been fitted wrong (the figures below).

The holes are the pixels without a reading inside the head's image region
(:func:`knitcap.head.no_return.head_image_region`: the head's pixels closed by :data:`CLOSE_PX`,
its holes filled), in connected parts, and only the parts at least :data:`MIN_HOLE_RADIUS` wide at
their widest (the largest inscribed radius, in metres at the median range of the head's readings
around the part): the thin bands an active-stereo camera leaves beside an edge and isolated
dropouts hide no nose tip. The rays come from the pinhole model fitted to the valid pixels
(:func:`knitcap.head.no_return.pinhole_ray_map`), so the check runs only on an organised cloud that
is one camera's image with the camera's position known; on any other cloud it is not run
(``checked`` False).

The three constants were chosen on three tuning populations (seeds 1-3, 30 heads, 4 placements, 3
sensors) in which each frame had, besides its own holes, with probability 0.3 a hole of 4-12 px
centred within half its radius of the true nose's pixel and with probability 0.3 one of 4-12 px
20-45 mm from the nose (``python scripts/head_fit_nose_hole.py run OUT.json --seed S`` then
``table``). With these settings (the median ring, 30 mm, a 4 mm slab, 15 mm) the check refused
116 of the 146 wrong fits there (nose > 10 mm or heading > 5 degrees off) and 68 of the 785 right
ones: none of the 404 with only the frames' own holes, 58 of the 75 with a hole over the nose
(whose tip the finder happened to get within 10 mm), 10 of the 306 with a hole beside it. On the
report populations (``knitcap study head-fit --population --refuse-hidden-nose --seed 0 / 1 / 2``)
the faces whose nose lies in a natural hole were mostly fitted right, and the refusal took 22
right fits with 8 wrong ones, while the worst fits (a plane found 10-27 degrees off beside a nose
in a hole, a tip found 15 mm above a hidden one) were not ahead of anything hidden. The figures
are in docs/results/head-fit-population.md, "Noses in a hole".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: The fit is refused where a hidden point of the symmetry plane lies this far (m) or more ahead of
#: the nose tip found (the module docstring).
MAX_HIDDEN_AHEAD = 0.015
#: Hidden points are sought within this (m) above and below the height of the tip found.
HEIGHT_BAND = 0.030
#: Hidden points further ahead than this (m) are air in front of the face, not a nose.
AHEAD_REACH = 0.045
#: A hole narrower than this (m, largest inscribed radius) hides no nose tip.
MIN_HOLE_RADIUS = 0.004
#: The closing (pixels) of the head's image region, as :func:`knitcap.head.no_return.no_return_rays`'s.
CLOSE_PX = 20
#: A nose tip lies within this (m) of the symmetry plane found: the hidden points sought are those
#: of the hole's rays within it (a camera in the plane sees the plane edge-on, and a ray beside the
#: plane's image line never crosses it near the face).
SLAB = 0.004
#: A nose stands at most this (m) ahead of the face around it: a hidden point further ahead of the
#: readings around its hole than this is air in front of the face (a ray through a hole on the lips
#: passes in front of the nose).
PROTRUSION = 0.030
#: The face around a hole stands where this quantile of the readings around it (along the face's
#: direction) stands: the median, since the ring around a hole over the lips reaches the underside
#: of the nose.
RING_QUANTILE = 0.5
#: The furthest (m) a hole's ray is followed from the camera: beyond any depth sensor's range.
MAX_RANGE = 10.0
#: The pinhole model of the rays is fitted to this many valid pixels (exact rays of one camera:
#: a few hundred fix its 8 degrees of freedom).
PINHOLE_PIXELS = 500


@dataclass(frozen=True)
class NoseHole:
    """What the check found: whether it could run (``checked``), the holes wide enough to hide a
    nose tip (``n_holes``, the widest one's inscribed radius ``widest`` m), how far ahead of the
    tip found (m) the furthest hidden point of the plane lies within the band (``hidden_ahead``,
    NaN where none), and whether that is enough for a nose to hide there (``nose_may_be_hidden``)."""

    checked: bool
    n_holes: int = 0
    widest: float = math.nan
    hidden_ahead: float = math.nan
    nose_may_be_hidden: bool = False

    def to_dict(self) -> dict[str, float | int | bool | None]:
        def mm(x: float) -> float | None:
            return None if not math.isfinite(x) else 1000.0 * x

        return {
            "checked": self.checked,
            "n_holes": self.n_holes,
            "widest_mm": mm(self.widest),
            "hidden_ahead_mm": mm(self.hidden_ahead),
            "nose_may_be_hidden": self.nose_may_be_hidden,
        }

    def message(self) -> str:
        """The one line that says what was found (for a refusal or a warning)."""
        return (
            f"the nose may be in a hole of the data: through a hole {2000 * self.widest:.0f} mm wide the "
            f"camera saw nothing up to {1000 * self.hidden_ahead:.0f} mm ahead of the nose tip found "
            f"(more than {1000 * MAX_HIDDEN_AHEAD:.0f} mm), where the nose could stand"
        )


def _interval(c0: float, c1: FloatArray, lo: float, hi: float) -> tuple[FloatArray, FloatArray]:
    """Per ray (slope ``c1``), the interval of t >= 0 on which lo <= c0 + t c1 <= hi (empty: lower >
    upper)."""
    with np.errstate(all="ignore"):  # a slope near zero: the ends go to +-inf, as they should
        a, b = (lo - c0) / c1, (hi - c0) / c1
    flat = np.abs(c1) < 1e-12
    inside = (c0 >= lo) & (c0 <= hi)
    t_lo = np.where(flat, np.where(inside, 0.0, np.inf), np.minimum(a, b))
    t_hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
    return np.maximum(t_lo, 0.0), t_hi


def furthest_hidden(
    rays: FloatArray,
    start: FloatArray,
    normal: FloatArray,
    up: FloatArray,
    forward: FloatArray,
    *,
    slab: float,
    band: float,
    cap: float,
    max_range: float = MAX_RANGE,
) -> float:
    """The furthest ahead (m, along ``forward``) of the points start + t ray, t >= 0, of the unit
    ``rays`` (n x 3) that lie within ``slab`` of the plane through the origin with unit ``normal``,
    within ``band`` of it along ``up``, and no further ahead than ``cap``; NaN where no ray has
    such a point. ``start`` is the camera less the nose tip found (the origin); a ray is followed
    no further than ``max_range`` (m, t <= max_range: a ray nearly parallel to the plane and the
    band would otherwise reach them billions of metres away). Each condition is an interval of t,
    so on each ray the furthest point is an end of their intersection."""
    r = np.asarray(rays, float)
    a = np.asarray(start, float)
    lo1, hi1 = _interval(float(a @ normal), r @ normal, -slab, slab)
    lo2, hi2 = _interval(float(a @ up), r @ up, -band, band)
    t_lo, t_hi = np.maximum(lo1, lo2), np.minimum(np.minimum(hi1, hi2), max_range)
    ok = t_lo <= t_hi
    if not np.any(ok):
        return math.nan
    f0, f1 = float(a @ forward), r[ok] @ forward
    with np.errstate(invalid="ignore"):  # an unbounded end (inf) times a zero slope
        f_lo = f0 + np.where(f1 == 0.0, 0.0, t_lo[ok] * f1)
        f_hi = f0 + np.where(f1 == 0.0, 0.0, t_hi[ok] * f1)
    f_min, f_max = np.minimum(f_lo, f_hi), np.maximum(f_lo, f_hi)
    reach = f_min <= cap  # some point of the segment is no further ahead than the cap
    if not np.any(reach):
        return math.nan
    return min(float(np.max(f_max[reach])), float(cap))


def nose_hole(
    points: ArrayLike,
    pixels: ArrayLike | None,
    shape: tuple[int, int] | None,
    head_index: ArrayLike,
    viewpoint: ArrayLike,
    nose_tip: ArrayLike,
    normal: ArrayLike,
    forward: ArrayLike,
    *,
    rng: np.random.Generator,
    max_hidden_ahead: float = MAX_HIDDEN_AHEAD,
    slab: float = SLAB,
    protrusion: float = PROTRUSION,
    ring_quantile: float = RING_QUANTILE,
) -> NoseHole:
    """Check the face found for a nose hidden in a hole of the data (the module docstring).
    ``points`` (n x 3, fitting frame, +z up) with their flat ``pixels`` in the ``shape`` image,
    ``head_index`` the head's points, ``viewpoint`` the camera, ``nose_tip`` the tip found,
    ``normal`` and ``forward`` the symmetry plane's unit normal and the face's direction
    (horizontal); ``rng`` seeds the pinhole fit's subsample; ``slab``, ``protrusion`` and
    ``ring_quantile`` are :data:`SLAB`, :data:`PROTRUSION` and :data:`RING_QUANTILE`."""
    from scipy import ndimage

    from knitcap.head.no_return import head_image_region, pinhole_ray_map

    if pixels is None or shape is None:
        return NoseHole(checked=False)
    p = np.asarray(points, float)
    pix = np.asarray(pixels, np.int64)
    vp = np.asarray(viewpoint, float)
    hidx = np.asarray(head_index, np.int64)
    if len(hidx) == 0:
        return NoseHole(checked=False)
    m = pinhole_ray_map(p, pix, shape, vp, rng=rng, n_fit=PINHOLE_PIXELS)
    if m is None:
        return NoseHole(checked=False)
    valid = np.zeros(shape, bool)
    valid.flat[pix] = True
    where = np.full(shape, -1, np.int64)  # each head pixel's point
    where.flat[pix[hidx]] = hidx
    hr, hc = np.divmod(pix[hidx], shape[1])
    pad = CLOSE_PX + 1
    r0, r1 = max(int(hr.min()) - pad, 0), min(int(hr.max()) + pad + 1, shape[0])
    c0, c1 = max(int(hc.min()) - pad, 0), min(int(hc.max()) + pad + 1, shape[1])
    where = where[r0:r1, c0:c1]
    holes = head_image_region(where >= 0, CLOSE_PX) & ~valid[r0:r1, c0:c1]
    labels, n = ndimage.label(holes)
    if n == 0:
        return NoseHole(checked=True)
    inscribed = ndimage.distance_transform_edt(holes)
    widest_px = np.asarray(ndimage.maximum(inscribed, labels, np.arange(1, n + 1)), float)
    # a pixel's angle at the image's centre, and the head's furthest range: a part narrower than the
    # least radius there is narrower everywhere (within the 25 % a pinhole's pixel angle varies)
    cen = np.array([shape[1] / 2.0, shape[0] / 2.0, 1.0])
    ra, rb = m @ cen, m @ (cen + np.array([1.0, 0.0, 0.0]))
    pixel_angle = math.acos(min(1.0, float(ra @ rb) / float(np.linalg.norm(ra) * np.linalg.norm(rb))))
    ranges = np.linalg.norm(p[hidx] - vp, axis=1)
    wide_enough = widest_px * float(ranges.max()) * pixel_angle * 1.25 >= MIN_HOLE_RADIUS
    tip = np.asarray(nose_tip, float)
    nrm = np.asarray(normal, float)
    nrm = nrm / np.linalg.norm(nrm)
    up = np.array([0.0, 0.0, 1.0]) - nrm[2] * nrm
    up /= np.linalg.norm(up)
    fwd = np.asarray(forward, float)
    fwd = fwd - (fwd @ nrm) * nrm - (fwd @ up) * up
    fwd /= np.linalg.norm(fwd)
    a = vp - tip
    n_wide, widest, ahead = 0, math.nan, math.nan
    slices = ndimage.find_objects(labels)
    for k in np.flatnonzero(wide_enough):
        sl = slices[k]
        # the part's own window, grown by the 2-pixel ring of readings around it
        g0, g1 = max(sl[0].start - 2, 0), min(sl[0].stop + 2, holes.shape[0])
        h0, h1 = max(sl[1].start - 2, 0), min(sl[1].stop + 2, holes.shape[1])
        part = labels[g0:g1, h0:h1] == k + 1
        ring = ndimage.binary_dilation(part, iterations=2) & ~part
        around = where[g0:g1, h0:h1][ring]
        around = around[around >= 0]
        if len(around) == 0:
            continue
        radius = float(widest_px[k]) * float(np.median(np.linalg.norm(p[around] - vp, axis=1))) * pixel_angle
        if radius < MIN_HOLE_RADIUS:
            continue
        n_wide += 1
        widest = radius if not math.isfinite(widest) else max(widest, radius)
        # a nose in the hole stands at most ``protrusion`` ahead of the face around it
        cap = min(AHEAD_REACH, float(np.quantile((p[around] - tip) @ fwd, ring_quantile)) + protrusion)
        rr, cc = np.nonzero(part)
        rays = np.stack([cc + h0 + c0, rr + g0 + r0, np.ones(len(rr))], axis=1) @ m.T
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        best = furthest_hidden(rays, a, nrm, up, fwd, slab=slab, band=HEIGHT_BAND, cap=cap)
        if math.isfinite(best):
            ahead = best if not math.isfinite(ahead) else max(ahead, best)
    hidden = math.isfinite(ahead) and ahead >= max_hidden_ahead
    return NoseHole(True, n_wide, widest, ahead, hidden)
