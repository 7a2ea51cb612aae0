"""Where a depth sensor's view of the head ends: the largest incidence at which it still returns a
reading (issue 14, item 3).

A depth camera loses a surface seen too obliquely: structured light and active stereo lose the
projected pattern's contrast, time of flight mixes the pixel's depths at the rim (and a fit must
leave those flying pixels out, :mod:`knitcap.head.footprint`). The head's outline in the image
(:mod:`knitcap.head.outline`) is then not where the camera's rays graze the head, at 90 degrees of
incidence, but where they meet it at the sensor's largest incidence theta_max: for a sphere of
radius R such a ray passes R sin(theta_max) from the centre, not R. Taken for a grazing ray, the
outline pulls the fit inward by R (1 - sin theta_max): 3.4 % of the radius at 75 degrees (the
RealSense D400 model of :mod:`knitcap.head.sensors`), 1.5 % at 80.

The incidence at which a given camera stops returning is not a constant one can look up: it
depends on the surface's material and colour, the range and the sensor's settings. It is measured
here, on each frame, from the head's own points: each point's incidence on its surface normal (the
smallest principal axis of its :data:`~knitcap.head.footprint.NORMAL_NEIGHBOURS` nearest points,
:func:`knitcap.head.footprint.point_normals`), and the rim's incidence is their
:data:`RIM_QUANTILE`-th percentile. On the sensors' models (theta_max 80, 80 and 75 degrees for
the kinect1, kinect2 and d435) the measure gave a median 87.0, 82.9 and 75.6 degrees over the
report population's frames (seed 0; 5-95 % of frames 85.8-87.9, 80.6-87.3, 74.1-76.9): the normals'
own noise spreads the incidences past the cut, most on the Kinect v1 (its lateral noise), and the
kinect2's flying pixels add their own, so the measure errs toward grazing, where the correction is
small. The percentile was chosen on the tuning population, against the 98th and 99.5th
(docs/head-model.md, "The unseen back of the head").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: The percentile of the head points' incidence taken for the rim's.
RIM_QUANTILE = 99.0
#: At most this many points are measured (a seeded subsample; their normals use all points).
RIM_POINTS = 3000
#: Fewer points than this say nothing about the rim: the outline is then taken as grazing.
MIN_RIM_POINTS = 200
#: A measure below this (degrees) is not taken for the sensor's: depth cameras return surfaces up
#: to 75-85 degrees of incidence, and a cloud whose points stop well short of the head's rim (a
#: region of interest that cuts the head, a surface too noisy for its normals) would otherwise move
#: the outline inward by a quarter of the radius (sin 50 degrees = 0.77). The report populations'
#: frames measured 72.8-88.9 degrees; none was raised to this floor.
RIM_FLOOR_DEG = 70.0


def point_incidence_deg(points: ArrayLike, surface: ArrayLike, viewpoint: ArrayLike) -> FloatArray:
    """The incidence (degrees, 0 = head-on, 90 = grazing) of the camera's ray at each of
    ``points`` on the surface the ``surface`` points sample (their local normals)."""
    from knitcap.head.footprint import point_normals

    p = np.asarray(points, float)
    ray = p - np.asarray(viewpoint, float)
    ray = ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
    cos = np.abs(np.einsum("ij,ij->i", point_normals(p, surface), ray))
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def rim_incidence_deg(
    points: ArrayLike,
    viewpoint: ArrayLike,
    *,
    quantile: float = RIM_QUANTILE,
    max_points: int = RIM_POINTS,
    rng: np.random.Generator | None = None,
) -> float | None:
    """The largest incidence (degrees) at which the sensor returned the surface the ``points``
    sample (the upper head's points, n x 3), seen from ``viewpoint``: the ``quantile``-th
    percentile of their incidences (see the module docstring); None with fewer than
    :data:`MIN_RIM_POINTS` points."""
    p = np.asarray(points, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < MIN_RIM_POINTS:
        return None
    q = p
    if len(p) > max_points:
        g = rng if rng is not None else np.random.default_rng(0)
        q = p[np.sort(g.choice(len(p), size=max_points, replace=False))]
    return float(np.percentile(point_incidence_deg(q, p, viewpoint), quantile))


def usable_rim_deg(measured_deg: float | None) -> float | None:
    """The rim's incidence the outline uses for a measure: at least :data:`RIM_FLOOR_DEG`, at most
    90 degrees (None stays None: the outline grazes)."""
    if measured_deg is None or not math.isfinite(measured_deg):
        return None
    return min(max(float(measured_deg), RIM_FLOOR_DEG), 90.0)


def rim_sine(incidence_deg: float | None) -> float:
    """sin(theta_max): the scaled distance from the centre at which an outline ray meets the
    head (1 for a grazing ray, and where the rim's incidence is unknown)."""
    if incidence_deg is None:
        return 1.0
    return math.sin(math.radians(min(max(float(incidence_deg), 0.0), 90.0)))
