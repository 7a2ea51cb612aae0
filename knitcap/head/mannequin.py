"""A procedural mannequin head: the project's own test and demo head (paper §III, §VII-A).

The paper's styrofoam head is a bald mannequin on a wooden base on a table. This module builds a
stand-in from a few explicit shapes, so that its ground truth (the ellipsoid of the upper head, the
nose tip, the symmetry plane) is known exactly.

Placement convention (scale 1, metres)
--------------------------------------
* The origin is the centre C of the ground-truth ellipsoid of the upper head, and the mesh frame is
  the head frame of :mod:`knitcap.geometry.ellipsoid`: **+x = u** (ear to ear, towards the head's
  right), **+y = v** (from the back of the head to the face: the face looks along +y), **+z = w**
  (up). The ground-truth rotation is the identity: alpha = beta = gamma = 0.
* Above the plane z = 0 (the ellipsoid's uv-plane) the skull *is* the ellipsoid with semi-axes
  a = 0.075 m, b = 0.10 m, c = 0.10 m (times ``scale``), except for the top of the nose bridge and
  the upper rims of the eye sockets, which reach a little above z = 0 at the front. The upper head
  is thus an oblate spheroid (b = c), the model of the paper (§III-A).
* Below z = 0 the head narrows smoothly (half-width 0.063 m at the jaw) into a boxier lower face,
  about vertical in profile (the chin 7 mm behind the forehead), down to the chin at about
  z = -0.12 m. The nose tip is at :data:`NOSE_TIP` = (0, 0.112, -0.035) m, 12 mm
  in front of the forehead and close to the head proportions of Fig. 3 / eq. (1)
  (C = P_nose - b v + c w / 3 would put it at (0, 0.100, -0.033) m).
* The symmetry plane is x = 0 (normal +x): the mesh is mirror symmetric in x.
* The neck is an elliptic cylinder (0.052 m by 0.058 m, its axis at y = -0.015 m) down to
  z = -0.26 m, blended smoothly into the head; the base is a box 0.18 x 0.18 x 0.03 m whose top is at
  z = -0.248 m (the neck's end sits in it); the table is a box 1.0 x 1.0 x 0.03 m, centred at
  x = 0, y = 0.2 m, its top at z = -0.278 m (the base stands on it).
* Everything scales with ``scale`` about the origin.

Mesh
----
Head, face, ears and neck form one star-shaped surface about the origin, built by moving the
vertices of a subdivided icosphere to a radial function r(direction): a closed, watertight,
self-intersection-free 2-manifold. The base and the table are separate watertight boxes; the
returned mesh concatenates the parts (they touch and overlap, they are not boolean-unioned), so
every component is watertight and ``mesh.is_watertight`` holds. Use :func:`mannequin_parts` for the
parts one by one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.model import HeadModel

FloatArray = NDArray[np.float64]

#: Semi-axes (a, b, c) of the ground-truth upper-head ellipsoid at scale 1, metres.
SEMI_AXES = (0.075, 0.10, 0.10)
#: Nose tip at scale 1 in the mesh (= head) frame, metres.
NOSE_TIP = (0.0, 0.112, -0.035)

_NECK_CENTER_Y = -0.015
_NECK_RADII = (0.052, 0.058)
_NECK_BOTTOM = -0.26
_BASE_TOP = -0.248
_BASE_SIZE = (0.18, 0.18, 0.03)
_TABLE_SIZE = (1.0, 1.0, 0.03)
_TABLE_CENTER_Y = 0.2
_UNION_POWER = 12.0


@dataclass(frozen=True)
class MannequinShape:
    """The proportions of a procedural head (scale 1, metres); the defaults are the mannequin
    described above. ``semi_axes``: the upper skull's a (half breadth), b (half length), c (height
    above the centre); ``nose_protrusion``: how far the tip stands out of the face (default: the
    mannequin's 15.6 mm, which puts the tip at :data:`NOSE_TIP`); ``nose_width``: the ridge's
    width factor (< 1 sharp, > 1 blunt); ``face_depth``: how far the lower face stands forward (+) or
    recedes (-) at the chin; ``chin``: the chin's bump; ``forehead_slope``: how far the top of the
    forehead recedes (a sloping forehead, + back)."""

    semi_axes: tuple[float, float, float] = SEMI_AXES
    nose_protrusion: float | None = None
    nose_width: float = 1.0
    face_depth: float = 0.0
    chin: float = 0.012
    forehead_slope: float = 0.0

    def tip_direction(self) -> FloatArray:
        p = np.asarray(NOSE_TIP, float) * np.array([1.0, self.semi_axes[1] / SEMI_AXES[1], 1.0])
        return p / np.linalg.norm(p)

    def nose_tip(self) -> FloatArray:
        """The nose tip (scale 1) for these proportions."""
        d = self.tip_direction()
        r = float(_skull_radius(d[None, :], self)[0])
        if self.nose_protrusion is None:
            h = float(np.linalg.norm(NOSE_TIP)) - float(
                _skull_radius(_nose_tip_direction()[None, :], MannequinShape())[0]
            )
        else:
            h = self.nose_protrusion
        return d * (r + h)


DEFAULT_SHAPE = MannequinShape()


def _smoothstep(x: FloatArray) -> FloatArray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _skull_radius(d: FloatArray, shape: MannequinShape | None = None) -> FloatArray:
    """Radius of the head without features along unit directions ``d`` (n, 3): the ground-truth
    ellipsoid for z >= 0, narrowing smoothly (C1) into the jaw below."""
    sh = DEFAULT_SHAPE if shape is None else shape
    a0, b0, c0 = sh.semi_axes
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    low = _smoothstep(-dz / 0.6)  # 0 at the equator, 1 towards the chin
    a = a0 - 0.012 * low
    b_front = b0 - 0.004 * low + sh.face_depth * low
    if sh.forehead_slope:
        b_front = b_front - sh.forehead_slope * _smoothstep(dz / 0.7) * (dz > 0)
    b_back = b0 - 0.010 * low
    b = np.where(dy >= 0, b_front, b_back)
    c = np.where(dz >= 0, c0, 0.13)
    # a boxier (superellipsoid) lower face, so that the face is about vertical down to the chin
    n = 2.0 + 1.2 * low * _smoothstep(dy / 0.4)
    return (np.abs(dx / a) ** n + np.abs(dy / b) ** n + np.abs(dz / c) ** n) ** (-1.0 / n)


def _nose_tip_direction() -> FloatArray:
    p = np.asarray(NOSE_TIP, float)
    return p / np.linalg.norm(p)


def _features(d: FloatArray, ears: bool, shape: MannequinShape | None = None) -> FloatArray:
    """Radial offsets of the face's features (nose, eye sockets, lips, chin) and the ears."""
    sh = DEFAULT_SHAPE if shape is None else shape
    psi = np.arctan2(d[:, 0], d[:, 1])  # azimuth from the front (+y) towards +x
    eta = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))  # elevation
    out = np.zeros(len(d))

    # Nose: a ridge from the bridge (eye level) down to the tip, whose height makes the tip land
    # exactly on NOSE_TIP; below the tip it falls off quickly to the upper lip.
    if shape is None or shape == DEFAULT_SHAPE:
        dt = _nose_tip_direction()
        r_tip = float(np.linalg.norm(NOSE_TIP))
        h_tip = r_tip - float(_skull_radius(dt[None, :])[0])
    else:
        dt = sh.tip_direction()
        h_tip = float(np.linalg.norm(sh.nose_tip())) - float(_skull_radius(dt[None, :], sh)[0])
    eta_tip = float(np.arcsin(dt[2]))
    eta_bridge = 0.02
    h_bridge = 0.0
    t = np.clip((eta - eta_tip) / (eta_bridge - eta_tip), 0.0, 1.0)
    prof = np.where(
        eta < eta_tip,
        h_tip * np.exp(-0.5 * ((eta - eta_tip) / 0.045) ** 2),
        np.where(
            eta <= eta_bridge,
            h_bridge + (h_tip - h_bridge) * (1.0 - t) ** 1.5,
            h_bridge * np.exp(-0.5 * ((eta - eta_bridge) / 0.04) ** 2),
        ),
    )
    width = np.where(eta < eta_tip, 0.13, 0.06 + 0.07 * (1.0 - t)) * sh.nose_width
    out += prof * np.exp(-0.5 * (psi / width) ** 2) * (np.abs(psi) < 1.2)

    # Eye sockets: shallow dents either side of the bridge.
    for side in (-1.0, 1.0):
        out -= 0.007 * np.exp(-0.5 * (((psi - side * 0.36) / 0.13) ** 2 + ((eta - 0.0) / 0.09) ** 2))
    # Lips and chin.
    out += 0.004 * np.exp(-0.5 * ((psi / 0.22) ** 2 + ((eta + 0.62) / 0.07) ** 2))
    out += sh.chin * np.exp(-0.5 * ((psi / 0.28) ** 2 + ((eta + 0.92) / 0.14) ** 2))
    if ears:
        for side in (-1.0, 1.0):
            dpsi = psi - side * (np.pi / 2 + 0.12)
            dpsi = (dpsi + np.pi) % (2 * np.pi) - np.pi
            q = np.sqrt((dpsi / 0.16) ** 2 + ((eta + 0.12) / 0.30) ** 2)
            # an ear: a raised rim (the helix) around a hollow (the concha), flat against the skull
            rim = np.exp(-0.5 * ((q - 0.85) / 0.18) ** 2)
            concha = 0.35 * np.exp(-0.5 * (q / 0.35) ** 2)
            out += 0.016 * (rim + concha) * (q < 1.6)
    return out


def _neck_radius(d: FloatArray) -> FloatArray:
    """Distance from the origin along ``d`` to the neck cylinder's surface (0 above z = 0)."""
    rx, ry = _NECK_RADII
    cy = _NECK_CENTER_Y
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    qa = (dx / rx) ** 2 + (dy / ry) ** 2
    qb = -2.0 * dy * cy / ry**2
    qc = (cy / ry) ** 2 - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = np.where(qa > 1e-12, (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa), np.inf)
        t_cap = np.where(dz < -1e-12, _NECK_BOTTOM / dz, np.inf)
    t = np.minimum(t_side, t_cap)
    return np.where(dz < 0, t, 0.0)


def _head_neck_mesh(ears: bool, neck: bool, subdivisions: int, shape: MannequinShape | None = None):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    d = np.asarray(sphere.vertices, float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = _skull_radius(d, shape) + _features(d, ears, shape)
    if neck:
        rn = _neck_radius(d)
        r = (r**_UNION_POWER + rn**_UNION_POWER) ** (1.0 / _UNION_POWER)
    return trimesh.Trimesh(vertices=d * r[:, None], faces=np.asarray(sphere.faces), process=False)


def _box(size: tuple[float, float, float], center: tuple[float, float, float]):
    import trimesh

    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(center))


def mannequin_parts(
    scale: float = 1.0,
    *,
    ears: bool = True,
    neck: bool = True,
    base: bool = True,
    table: bool = False,
    subdivisions: int = 6,
    shape: MannequinShape | None = None,
) -> dict[str, object]:
    """The mannequin's parts as separate watertight ``trimesh.Trimesh`` objects: ``"head"`` (head,
    face, ears and neck as one surface), and where asked ``"base"`` and ``"table"``; metres, in the
    frame described in the module docstring, scaled by ``scale`` about the origin."""
    if not np.isfinite(scale) or scale <= 0:
        raise KnitcapError(f"mannequin scale must be a number > 0, got {scale}")
    if not 3 <= subdivisions <= 7:
        raise KnitcapError(f"mannequin subdivisions must be 3..7, got {subdivisions}")
    parts: dict[str, object] = {"head": _head_neck_mesh(ears, neck, subdivisions, shape)}
    if base:
        parts["base"] = _box(_BASE_SIZE, (0.0, _NECK_CENTER_Y, _BASE_TOP - _BASE_SIZE[2] / 2))
    if table:
        top = _BASE_TOP - _BASE_SIZE[2]
        parts["table"] = _box(_TABLE_SIZE, (0.0, _TABLE_CENTER_Y, top - _TABLE_SIZE[2] / 2))
    for mesh in parts.values():
        mesh.apply_scale(scale)  # type: ignore[attr-defined]
    return parts


def mannequin_mesh(
    scale: float = 1.0,
    *,
    ears: bool = True,
    neck: bool = True,
    base: bool = True,
    table: bool = False,
    subdivisions: int = 6,
    shape: MannequinShape | None = None,
):
    """The procedural mannequin head as one ``trimesh.Trimesh`` (the concatenation of the
    watertight parts of :func:`mannequin_parts`): metres, +z up, face toward +y, the centre of the
    ground-truth upper-head ellipsoid at the origin (see the module docstring for every position).
    ``subdivisions`` of the icosphere: 6 gives 40,962 head vertices (about 2 mm apart)."""
    import trimesh

    parts = mannequin_parts(
        scale, ears=ears, neck=neck, base=base, table=table, subdivisions=subdivisions, shape=shape
    )
    return trimesh.util.concatenate(list(parts.values()))


def mannequin_head_model(scale: float = 1.0) -> HeadModel:
    """The mannequin's ground truth in its mesh frame (paper §III): the ellipsoid of the upper head
    (centre at the origin, u v w = x y z, semi-axes (0.075, 0.10, 0.10) m times ``scale``), the nose
    tip and the symmetry plane x = 0."""
    if not np.isfinite(scale) or scale <= 0:
        raise KnitcapError(f"mannequin scale must be a number > 0, got {scale}")
    ell = Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, np.asarray(SEMI_AXES) * scale)
    return HeadModel(
        ellipsoid=ell,
        frame_id="mannequin",
        nose_tip=np.asarray(NOSE_TIP, float) * scale,
        symmetry_plane=(np.zeros(3), np.array([1.0, 0.0, 0.0])),
        extra={"source": "knitcap.head.mannequin", "scale": float(scale)},
    )
