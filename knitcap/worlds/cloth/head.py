"""The cloth world's head as a pluggable collider: an analytic ellipsoid on a neck, or any mesh.

Both live in the head frame of :mod:`knitcap.geometry.ellipsoid` (origin C, axes u v w; +w up, the
face toward +v). MuJoCo collides a mesh geom through its convex hull, which would fill the nape
under the occiput, exactly the concavity that holds a cap. A mesh head is therefore cut into
horizontal slabs (along w) and each slab becomes one convex piece: the vertical profile (crown,
occiput, nape, neck, chin) survives at the slab resolution, while concavities within a slab (between
an ear and the skull) are filled.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]

KINDS = ("ellipsoid", "mesh")


@dataclass(frozen=True)
class HeadShape:
    """A head collider in the head frame. ``kind`` is "ellipsoid" (the ellipsoid itself on a neck
    cylinder of ``neck_radius``) or "mesh" (convex ``pieces``, each an (n, 3) vertex array);
    ``nape`` is the head-frame height (w) of the nape under the occiput, where the back of the rim is
    hooked at the start, and ``nape_radius`` the distance from the neck axis there."""

    kind: str
    nape: float
    nape_radius: float
    neck_radius: float = 0.045
    pieces: tuple[FloatArray, ...] = ()
    neck_axis_v: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise KnitcapError(f"head shape must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "mesh" and not self.pieces:
            raise KnitcapError("a mesh head needs at least one convex piece")

    def mjcf(self, semi_axes: FloatArray, friction: float) -> tuple[str, str]:
        """(asset XML, geom XML) of the head; the geoms go inside a body at C oriented like u v w."""
        rgba = 'rgba="0.93 0.86 0.78 1"'
        fr = f'friction="{friction:.6g} 0.005 0.0001"'
        if self.kind == "ellipsoid":
            a, b, c = (float(x) for x in semi_axes)
            neck_len = c + 0.12
            geoms = (
                f'<geom name="head" type="ellipsoid" size="{a:.6g} {b:.6g} {c:.6g}" {rgba} {fr}/>\n'
                f'<geom name="neck" type="cylinder" size="{self.neck_radius:.6g} {neck_len / 2:.6g}" '
                f'pos="0 0 {-neck_len / 2:.6g}" {rgba} {fr}/>\n'
                f'<geom name="base" type="box" size="0.09 0.09 0.015" pos="0 0 {-neck_len - 0.015:.6g}" '
                f'rgba="0.55 0.4 0.25 1" {fr}/>\n'
            )
            return "", geoms
        assets, geoms = [], []
        for i, piece in enumerate(self.pieces):
            verts = " ".join(f"{x:.5f}" for x in np.asarray(piece, float).ravel())
            assets.append(f'<mesh name="head_piece{i}" vertex="{verts}"/>')
            geoms.append(f'<geom name="head_piece{i}" type="mesh" mesh="head_piece{i}" {rgba} {fr}/>')
        return "\n".join(assets) + "\n", "\n".join(geoms) + "\n"

    def nape_points(self, n: int = 3, spread: float = math.radians(40.0)) -> FloatArray:
        """``n`` head-frame points around the back of the neck at the nape (the helper fingers' goals)."""
        ang = np.linspace(-spread, spread, n)
        r = self.nape_radius
        return np.stack([r * np.sin(ang), self.neck_axis_v - r * np.cos(ang), np.full(n, self.nape)], axis=1)

    def scaled(self, s: float) -> HeadShape:
        """The same head scaled by ``s`` about C."""
        return HeadShape(
            self.kind,
            self.nape * s,
            self.nape_radius * s,
            self.neck_radius * s,
            tuple(np.asarray(p) * s for p in self.pieces),
            self.neck_axis_v * s,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "nape": self.nape,
            "nape_radius": self.nape_radius,
            "neck_radius": self.neck_radius,
            "pieces": len(self.pieces),
        }


def ellipsoid_head(semi_axes: FloatArray, neck_radius: float = 0.045) -> HeadShape:
    """The analytic head: the ellipsoid itself on a neck cylinder. The nape is where the ellipsoid
    narrows to the neck, plus a finger's width."""
    a, b, c = (float(x) for x in semi_axes)
    if neck_radius >= min(a, b):
        raise KnitcapError(f"the neck radius {neck_radius} m must be smaller than the head's a and b")
    z = -c * math.sqrt(1.0 - (neck_radius / b) ** 2)
    return HeadShape("ellipsoid", nape=z - 0.01, nape_radius=neck_radius + 0.012, neck_radius=neck_radius)


def mesh_head(mesh: Any, slabs: int = 14, z_min: float | None = None) -> HeadShape:
    """A head from any ``trimesh.Trimesh`` in the head frame (metres), cut into ``slabs`` horizontal
    convex pieces from its top down to ``z_min`` (default: its bottom). The nape is found from the
    mesh's back profile: the narrowest point below the most protruding point of the occiput."""
    import trimesh
    from scipy.spatial import ConvexHull

    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise KnitcapError("a mesh head must be a non-empty trimesh.Trimesh")
    verts = np.asarray(mesh.vertices, float)
    top = float(verts[:, 2].max())
    bottom = float(verts[:, 2].min()) if z_min is None else float(z_min)
    if not top - bottom > 0.05:
        raise KnitcapError("the head mesh is smaller than 5 cm in height: is it in metres?")
    levels = np.linspace(bottom, top, slabs + 1)
    edges = np.asarray(mesh.edges_unique)
    z1, z2 = verts[edges[:, 0], 2], verts[edges[:, 1], 2]
    cuts = []
    for z0 in levels:  # where the mesh's edges cross each cutting plane
        cross = (z1 - z0) * (z2 - z0) < 0
        t = (z0 - z1[cross]) / (z2[cross] - z1[cross])
        e = edges[cross]
        cuts.append(verts[e[:, 0]] + t[:, None] * (verts[e[:, 1]] - verts[e[:, 0]]))
    pieces = []
    profile = []
    for i, (lo, hi) in enumerate(itertools.pairwise(levels)):
        inside = verts[(verts[:, 2] >= lo) & (verts[:, 2] <= hi)]
        pts = np.concatenate([inside, cuts[i], cuts[i + 1]])
        if len(pts) < 8:
            continue
        pieces.append(pts[ConvexHull(pts).vertices])
        profile.append((0.5 * (lo + hi), float(np.min(pts[:, 1])), float(np.mean(pts[:, 1]))))
    if not pieces:
        raise KnitcapError("the head mesh could not be cut into convex pieces")
    zs = np.array([p[0] for p in profile])
    back = np.array([p[1] for p in profile])
    # The occiput: the most protruding back point in the upper head; the nape: the narrowest back
    # extent below it, within 12 cm.
    upper = zs > bottom + 0.3 * (top - bottom)
    i_occ = int(np.flatnonzero(upper)[np.argmin(back[upper])])
    below = np.flatnonzero((zs < zs[i_occ]) & (zs > zs[i_occ] - 0.12))
    if below.size == 0:
        raise KnitcapError("the head mesh has no neck below the occiput")
    i_nape = int(below[np.argmax(back[below])])
    axis_v = float(profile[i_nape][2])
    nape_r = float(axis_v - back[i_nape]) + 0.012
    neck_r = float(np.min(axis_v - back[below]))
    return HeadShape(
        "mesh",
        nape=float(zs[i_nape]) + 0.005,
        nape_radius=nape_r,
        neck_radius=neck_r,
        pieces=tuple(pieces),
        neck_axis_v=axis_v,
    )
