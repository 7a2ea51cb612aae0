"""The visible silhouette as a constraint on the unseen back of the head (issue 14, item 3).

The camera sees past the head: the table or the wall behind it. Each such reading is a ray from
the camera that met nothing before its point, so the head, and the ellipsoid's upper half, must
not cross it. Where the fitted ellipsoid is too long at the back (b = c too large, the paper's
single-view ambiguity), its top-back sticks out of the head's silhouette and crosses the rays that
graze past the crown. :class:`FreeSpace` holds such rays; :meth:`FreeSpace.penetration` measures how
deep each candidate ellipsoid's upper half reaches into them, in closed form (the minimum of the
ellipsoid's scaled radius along each ray segment), and the refinement adds the squared depths,
each counted like a point, to its objective. With ``--back no-return`` pixels without a reading
beside the head are such rays too (:mod:`knitcap.head.no_return`), each weighted like
:data:`RAY_WEIGHT` points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.geometry.rays import nearest_on_rays_parts

FloatArray = NDArray[np.float64]
#: How much each free-space ray counts in the refinement's objective with the no-return rays
#: (``--back no-return``), in points (the squared depth to which a candidate crosses a ray,
#: weighted like this many points' squared distances; 1 with ``--back silhouette``). Of the weights
#: 1, 3 and 10 screened on the tuning population (kinect1, d435: 10 heads x 3 placements) 10 cut
#: the worst ratios most.
RAY_WEIGHT = 10.0
#: The last part of a ray (m) that may touch the head: the point itself may lie on the neck or
#: the shoulders right behind it.
END_MARGIN = 0.02


@dataclass(frozen=True)
class FreeSpace:
    """Rays from ``origin`` (the camera) to ``ends`` (points seen behind or beside the head)."""

    origin: FloatArray
    ends: FloatArray

    def __len__(self) -> int:
        return len(self.ends)

    def penetration(self, centers: FloatArray, rots: FloatArray, axes: FloatArray) -> FloatArray:
        """Depth (m, >= 0) to which each candidate ellipsoid's upper half (local z >= 0) reaches into
        each ray: (k, m). Zero for rays that it does not cross."""
        d_world = self.ends - self.origin  # (m, 3)
        length = np.linalg.norm(d_world, axis=1)
        t_max = np.maximum(length - END_MARGIN, 0.0)
        _, q, s, _ = nearest_on_rays_parts(
            self.origin, d_world / length[:, None], centers, rots, axes, t_max=t_max
        )
        upper = q[2] >= 0.0
        depth = np.where((s < 1.0) & upper, (1.0 - s) * np.min(axes, axis=1)[:, None], 0.0)
        return depth


def free_space_rays(
    points: ArrayLike,
    head_index: ArrayLike,
    viewpoint: ArrayLike,
    *,
    radius: float = 0.25,
    max_rays: int = 800,
    rng: np.random.Generator | None = None,
    no_return: ArrayLike | None = None,
) -> FreeSpace:
    """Rays to the cloud's points that are not the head, end beyond the head's centroid (seen from
    the viewpoint) and pass within ``radius`` of it; a seeded subsample of at most ``max_rays``.
    ``no_return``: ends of the rays of pixels without a reading that graze the head
    (:mod:`knitcap.head.no_return`), added to them."""
    p = np.asarray(points, float)
    vp = np.asarray(viewpoint, float)
    mask = np.ones(len(p), bool)
    mask[np.asarray(head_index, int)] = False
    head = p[~mask]
    centroid = head.mean(axis=0)
    others = p[mask]
    rel = others - vp
    dist = np.linalg.norm(rel, axis=1)
    unit = rel / np.maximum(dist, 1e-12)[:, None]
    to_c = centroid - vp
    along = unit @ to_c
    closest = np.linalg.norm(to_c[None, :] - along[:, None] * unit, axis=1)
    keep = (closest < radius) & (dist > np.linalg.norm(to_c))
    ends = others[keep]
    if len(ends) > max_rays:
        g = rng if rng is not None else np.random.default_rng(0)
        ends = ends[np.sort(g.choice(len(ends), max_rays, replace=False))]
    if no_return is not None and len(no_return):
        ends = np.concatenate([ends, np.asarray(no_return, float).reshape(-1, 3)])
    return FreeSpace(vp.copy(), ends)
