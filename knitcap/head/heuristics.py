"""Step (d) of paper §III-A: the initial ellipsoid from head-proportion heuristics (Fig. 3, eq. 1).

* gamma from the symmetry plane, beta = 0, alpha from the cylinder fit (the rotation is given);
* d_vert = a high percentile of the distances of the head points above the nose tip from the
  uv-plane through the nose tip; b = c = 3/4 d_vert (an oblate spheroid);
* a = a high percentile of the horizontal distances of the head points from the symmetry plane
  (beyond the paper: of the head points above the nose tip, as d_vert's; see below);
* C = P_nose - b v + c w / 3   (eq. 1).

The half-width from the points above the nose tip (``width_above_nose``, the default; False: every
head point, the paper's). The head region is the largest connected region in the region of
interest, and a head on shoulders (a person; the LeePerrySmith scan, head and shoulders on the
table) brings its shoulders into it: seen from a spread of cameras (0.7-1.3 m, 30-60 degrees), 37 of
the report population's 396 fitted frames of scan heads started with a 1.5-2.0 times the head's best
spheroid's (the shoulders' width, 12-15 cm below the nose tip), and the refinement then had 60
generations to halve it. On one of them (rs06, Kinect v2, 1.23 m, 38 degrees) 2 of 8 seeds had not
converged by then and ended with the head 41-44 mm too long (ratio 3.2; a third 1.6). Above the nose tip the
skull is the head's widest part: the initial a was 0.75-0.94 of the best spheroid's on those 396.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Initialisation:
    """The initial ellipsoid and the two measured head proportions (metres)."""

    ellipsoid: Ellipsoid
    d_vert: float
    half_width: float


def initial_ellipsoid(
    points: ArrayLike,
    nose_tip: ArrayLike,
    head2world: ArrayLike,
    *,
    vertical_percentile: float = 98.0,
    width_percentile: float = 95.0,
    width_above_nose: bool = True,
) -> Initialisation:
    """The initial ellipsoid of paper §III-A from the head points, the nose tip and the rotation
    (columns u, v, w: u the symmetry plane's normal, w the tilted up axis); the half-width from the
    points above the nose tip (``width_above_nose``) or from every head point (the paper's)."""
    p = np.asarray(points, float)
    nose = np.asarray(nose_tip, float)
    rot = np.asarray(head2world, float)
    u, v, w = rot[:, 0], rot[:, 1], rot[:, 2]
    rel = p - nose
    height = rel @ w
    above = height[height > 0]
    if len(above) < 20:
        raise KnitcapError("too few head points above the nose tip to size the head")
    d_vert = float(np.percentile(above, vertical_percentile))
    horiz = np.abs(rel @ u)
    if width_above_nose:
        horiz = horiz[height > 0]
    half_width = float(np.percentile(horiz, width_percentile))
    b = c = 0.75 * d_vert
    a = half_width
    if not (0.02 < a < 0.5 and 0.02 < b < 0.5):
        raise KnitcapError(
            f"the head proportions are not those of a head (half-width {a:.3f} m, height above the nose "
            f"{d_vert:.3f} m); is the cloud in metres?"
        )
    center = nose - b * v + c * w / 3.0  # eq. (1)
    return Initialisation(Ellipsoid.from_rotation(center, rot, [a, b, c]), d_vert, half_width)
