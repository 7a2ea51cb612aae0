"""What the cloth world measures on the settled cap: is it on the head, how evenly does the rim sit,
how much of the crown does it cover, is part of the edge folded in.

All measurements are in the head frame (origin C, axes u v w) of the policy ellipsoid.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.worlds.cloth.model import CapMesh

FloatArray = NDArray[np.float64]


def crown_samples(ellipsoid: Ellipsoid, count: int = 200, w_min: float = 0.5) -> FloatArray:
    """``count`` evenly spread head-frame points on the ellipsoid's crown (w > w_min * c), by a
    Fibonacci lattice on the spherical cap."""
    i = np.arange(count) + 0.5
    z = 1.0 - (1.0 - w_min) * i / count
    ang = math.pi * (3.0 - math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    unit = np.stack([r * np.cos(ang), r * np.sin(ang), z], axis=1)
    return unit * ellipsoid.semi_axes


def cap_measures(
    ellipsoid: Ellipsoid, cap: CapMesh, vertices_world: FloatArray, coverage_radius: float | None = None
) -> dict[str, float | bool]:
    """The measures of a settled cap (``vertices_world``: (n, 3) flex vertex positions).

    * ``on_head``: the rim's centroid lies inside the head ellipsoid (the opening encircles the
      head) and the crown pole is above the ellipsoid's equator (w > 0).
    * ``rim_spread``: RMS distance (m) of the rim vertices from their best-fitting plane: how
      evenly the rim sits (0 for a flat, level-or-tilted ring).
    * ``crown_coverage``: the fraction of points on the crown of the ellipsoid (w > c / 2) within
      ``coverage_radius`` (default 1.2 mesh spacings) of a cap vertex.
    * ``folded``: the fraction of rim columns whose edge points back towards the crown (the rim
      vertex lies closer to the crown than the vertex above it, along the cap's axis): folded in.
    """
    local = ellipsoid.to_local(vertices_world)
    rim = local[cap.rim]
    ring1 = local[cap.rings[1]]
    crown = local[cap.pole]
    centroid = rim.mean(axis=0)
    inside = float(np.sum((centroid / ellipsoid.semi_axes) ** 2)) < 1.0
    on_head = bool(inside and crown[2] > 0.0)
    centred = rim - centroid
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    spread = float(np.sqrt(np.mean((centred @ normal) ** 2)))
    axis = centroid - crown
    norm = float(np.linalg.norm(axis))
    axis = axis / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])
    folded = float(np.mean((rim - ring1) @ axis < 0.0))
    spacing = 2.0 * math.pi * float(np.mean(np.linalg.norm(centred, axis=1))) / len(cap.rim)
    radius = 1.2 * max(spacing, 0.015) if coverage_radius is None else coverage_radius
    samples = crown_samples(ellipsoid)
    d2 = np.min(np.sum((samples[:, None, :] - local[None, :, :]) ** 2, axis=2), axis=1)
    coverage = float(np.mean(d2 <= radius * radius))
    return {
        "on_head": on_head,
        "rim_spread": spread,
        "crown_coverage": coverage,
        "folded": folded,
        "rim_height_mean": float(centroid[2]),
        "crown_height": float(crown[2]),
    }
