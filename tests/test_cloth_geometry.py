"""The cap mesh, the settled-cap measures and the mesh head collider (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.worlds.cloth.head import ellipsoid_head, mesh_head
from knitcap.worlds.cloth.heads import default_head
from knitcap.worlds.cloth.metrics import cap_measures
from knitcap.worlds.cloth.model import cap_mesh
from knitcap.worlds.cloth.params import ClothParams


def test_cap_mesh_is_a_closed_crown_with_an_open_rim() -> None:
    p = ClothParams()
    cap = cap_mesh(p)
    n = p.cap_around
    assert len(cap.points) == n * (p.cap_body_rings + p.cap_crown_rings) + 1
    np.testing.assert_allclose(np.linalg.norm(cap.points[cap.rim, :2], axis=1), p.cap_rim_radius)
    # every edge is shared by two triangles except the rim's n edges
    edges: dict[tuple[int, int], int] = {}
    for tri in cap.triangles:
        for i in range(3):
            e = tuple(sorted((int(tri[i]), int(tri[(i + 1) % 3]))))
            edges[e] = edges.get(e, 0) + 1
    boundary = [e for e, k in edges.items() if k == 1]
    assert len(boundary) == n and all(k in (1, 2) for k in edges.values())
    assert set(np.unique(boundary)) == set(cap.rim.tolist())


def _cap_on_head(rim_height: float, shift: float = 0.0) -> tuple:
    head = default_head().ellipsoid
    cap = cap_mesh(ClothParams())
    pts = cap.points.copy()
    pts[:, 2] += rim_height
    pts[:, 0] += shift
    return head, cap, head.to_world(pts)


def test_measures_of_an_upright_cap_on_the_head() -> None:
    head, cap, world = _cap_on_head(0.02)
    m = cap_measures(head, cap, world)
    assert m["on_head"] is True
    assert m["rim_spread"] == pytest.approx(0.0, abs=1e-9)
    assert m["folded"] == 0.0
    assert m["crown_coverage"] > 0.5
    assert m["rim_height_mean"] == pytest.approx(0.02)


def test_measures_of_a_cap_off_the_head() -> None:
    head, cap, world = _cap_on_head(-0.25, shift=0.3)
    m = cap_measures(head, cap, world)
    assert m["on_head"] is False
    assert m["crown_coverage"] == 0.0


def test_folded_rim_is_detected() -> None:
    head, cap, world = _cap_on_head(0.02)
    local = head.to_local(world)
    # fold four rim vertices up inside the cap, above the ring next to them
    for v in cap.rim[:4]:
        local[v, 2] += 0.05
        local[v, :2] *= 0.8
    m = cap_measures(head, cap, head.to_world(local))
    assert m["folded"] == pytest.approx(4 / len(cap.rim))
    assert m["rim_spread"] > 0.005


def test_ellipsoid_head_nape_is_under_the_occiput() -> None:
    shape = ellipsoid_head(np.array([0.08, 0.10, 0.11]), 0.045)
    assert -0.11 - 0.02 < shape.nape < -0.09
    pts = shape.nape_points()
    assert np.all(pts[:, 1] < -0.04)
    with pytest.raises(KnitcapError, match="neck radius"):
        ellipsoid_head(np.array([0.04, 0.10, 0.11]), 0.045)


def test_mesh_head_keeps_the_nape() -> None:
    import trimesh

    skull = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    skull.apply_translation((0.0, 0.0, 0.0))
    neck = trimesh.creation.cylinder(radius=0.045, height=0.2)
    neck.apply_translation((0.0, 0.0, -0.15))
    shape = mesh_head(trimesh.util.concatenate([skull, neck]), slabs=16)
    assert shape.kind == "mesh" and len(shape.pieces) >= 10
    # the nape lies below the skull's widest point and the pieces there are narrower than the skull
    assert shape.nape < -0.05
    assert shape.nape_radius < 0.1
    with pytest.raises(KnitcapError, match="trimesh"):
        mesh_head("not a mesh")
