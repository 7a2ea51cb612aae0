"""The grasp point of §VIII: "the highest intersection point between the fabric and the symmetry
plane of the face"."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.worlds.cloth.model import CapMesh

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Grasp:
    """The grasp of §VIII: ``point`` (head frame) is the highest point of the cut of the cap's
    mid-surface with the symmetry plane u = 0 on the face side (v >= 0), in the cap triangle
    ``triangle`` (three vertex ids); ``vertex`` is that triangle's vertex nearest to the point (the one
    the finger pinches)."""

    point: FloatArray
    triangle: tuple[int, int, int]
    vertex: int


def grasp_point(ellipsoid: Ellipsoid, cap: CapMesh, vertices_world: FloatArray) -> Grasp | None:
    """The highest intersection of the cap's mid-surface with the face's symmetry plane (§VIII).

    The symmetry plane is the vw-plane of ``ellipsoid`` (u = 0): a robot uses its *perceived* head
    here. The face side is v >= 0. Each cap triangle that the plane crosses meets it in a segment
    whose ends lie on the triangle's edges; the segment is clipped to v >= 0, and of all clipped
    segments' ends the highest (largest w) is the grasp point. None when the plane meets no fabric on
    the face side."""
    local = ellipsoid.to_local(np.asarray(vertices_world, float))
    best: tuple[float, FloatArray, tuple[int, int, int]] | None = None
    for tri in np.asarray(cap.triangles, np.int64):
        ids = (int(tri[0]), int(tri[1]), int(tri[2]))
        cuts = []
        for i, j in ((ids[0], ids[1]), (ids[1], ids[2]), (ids[2], ids[0])):
            p, q = local[i], local[j]
            if p[0] * q[0] > 0.0 or (p[0] == 0.0 and q[0] == 0.0):
                continue
            x = p + (p[0] / (p[0] - q[0])) * (q - p)
            x[0] = 0.0
            cuts.append(x)
        if not cuts:
            continue
        ends = [x for x in cuts if x[1] >= 0.0]
        a0, b0 = cuts[0], cuts[-1]
        if a0[1] * b0[1] < 0.0:  # the segment crosses v = 0: clip it there
            ends.append(a0 + (a0[1] / (a0[1] - b0[1])) * (b0 - a0))
            ends[-1][1] = 0.0
        for x in ends:
            if best is None or x[2] > best[0]:
                best = (float(x[2]), x, ids)
    if best is None:
        return None
    point, ids = best[1], best[2]
    vertex = ids[int(np.argmin(np.linalg.norm(local[list(ids)] - point, axis=1)))]
    return Grasp(point=point.copy(), triangle=ids, vertex=vertex)
