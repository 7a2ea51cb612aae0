"""The MJCF of the cloth world: head, neck and base, the knit cap as an elastic 2-D flex shell, two
mocap hands tied to the rim by ``connect`` equalities, and three helper fingers for the pre-roll.

MuJoCo 4 settings (see ``docs/cloth-world.md``): the discrete integrator (flex elasticity is not
integrated implicitly any more), the CG solver, pyramidal friction cones; the cap is a
``flexcomp type="direct" dim="2"`` built here from Python, its elasticity ``elastic2d="both"``
(stretching and bending), no self-collision.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.worlds.cloth.head import HeadShape
from knitcap.worlds.cloth.params import ClothParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The equality constraints, in this order: left and right pinch, then the helper fingers.
PINCH_LEFT, PINCH_RIGHT = 0, 1
N_HELPERS = 3


@dataclass(frozen=True)
class CapMesh:
    """The cap in its own frame: the rim circle at z = 0 (vertex i at angle 2 pi i / n from +x),
    the crown pole on +z. ``rings[k]`` are the vertex ids of ring k (ring 0 the rim); the last
    vertex is the crown pole."""

    points: FloatArray
    triangles: IntArray
    rings: IntArray

    @property
    def pole(self) -> int:
        return len(self.points) - 1

    @property
    def rim(self) -> IntArray:
        return self.rings[0]


def cap_mesh(params: ClothParams) -> CapMesh:
    """An open cylinder of ``cap_length`` with a hemispherical crown, triangulated ring by ring."""
    n, r, length = params.cap_around, params.cap_rim_radius, params.cap_length
    ang = 2.0 * math.pi * np.arange(n) / n
    rings_xyz = []
    for k in range(params.cap_body_rings):
        z = length * k / (params.cap_body_rings - 1)
        rings_xyz.append(np.stack([r * np.cos(ang), r * np.sin(ang), np.full(n, z)], axis=1))
    for k in range(1, params.cap_crown_rings + 1):
        el = 0.5 * math.pi * k / (params.cap_crown_rings + 1)
        rr = r * math.cos(el)
        rings_xyz.append(
            np.stack([rr * np.cos(ang), rr * np.sin(ang), np.full(n, length + r * math.sin(el))], 1)
        )
    points = np.concatenate([*rings_xyz, [[0.0, 0.0, length + r]]])
    rings = np.arange(len(rings_xyz) * n).reshape(len(rings_xyz), n)
    tris = []
    for r0, r1 in itertools.pairwise(rings):
        for i in range(n):
            j = (i + 1) % n
            tris.append((r0[i], r0[j], r1[j]))
            tris.append((r0[i], r1[j], r1[i]))
    pole = len(points) - 1
    tris.extend((rings[-1][i], rings[-1][(i + 1) % n], pole) for i in range(n))
    return CapMesh(points=points, triangles=np.asarray(tris, dtype=np.int64), rings=rings)


@dataclass(frozen=True)
class ModelLayout:
    """Where things are in the compiled model: the cap's vertex ids, the pinched rim vertices, the
    helper vertices and their goals (world), the hands' start positions, the cap's start pose."""

    xml: str
    cap: CapMesh
    pinch_vertices: tuple[int, int]
    helper_vertices: tuple[int, ...]
    helper_goals: FloatArray
    hand_start: FloatArray
    cap_start: FloatArray


def _fmt(values: FloatArray) -> str:
    return " ".join(f"{x:.6g}" for x in np.asarray(values, float).ravel())


def _quat_wxyz(rotation: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def build_mjcf(
    ellipsoid: Ellipsoid, shape: HeadShape, params: ClothParams, hand_start: FloatArray
) -> ModelLayout:
    """The model's XML for a head (the policy ellipsoid and its collider), the parameters and the
    hands' start positions ``hand_start`` (2, 3) = (left, right) in the world.

    The cap starts behind the head, its opening towards the face (+v), its rim top (+w) at the
    hands: the rim vertices ``pinch_angle`` either side of the rim top are tied to the hands, the
    three lowest rim vertices to the helper fingers that hook the back of the rim under the
    occiput during the pre-roll."""
    cap = cap_mesh(params)
    n = params.cap_around
    r = params.cap_rim_radius
    # Cap frame -> head frame: cap z (rim to crown) -> -v; cap x (rim vertex 0, the rim top) -> +w;
    # cap y -> u x ... chosen so that vertex k (angle +pinch) lies on +u: cap y -> -u.
    b = float(ellipsoid.b)
    cap2head = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    rim_center = np.array([0.0, -(b + params.delta) - 0.005, -r * math.cos(params.pinch_angle)])
    local = cap.points @ cap2head.T + rim_center
    world = ellipsoid.to_world(local)
    k = round(params.pinch_angle / (2.0 * math.pi / n))
    left_v, right_v = int(cap.rim[k % n]), int(cap.rim[(-k) % n])
    if ellipsoid.to_local(world[left_v])[0] > 0:  # keep "left" on the -u side
        left_v, right_v = right_v, left_v
    helpers = tuple(int(cap.rim[(n // 2 + d) % n]) for d in (-2, 0, 2))
    goals = ellipsoid.to_world(shape.nape_points(N_HELPERS))
    # order the goals like the helper vertices along u
    hu = ellipsoid.to_local(world[list(helpers)])[:, 0]
    goals = goals[np.argsort(np.argsort(hu))] if len(set(np.round(hu, 6))) == N_HELPERS else goals
    assets, head_geoms = shape.mjcf(ellipsoid.semi_axes, params.friction)
    quat = _quat_wxyz(ellipsoid.head2world)
    ground = float(np.min(world[:, 2])) - 0.3
    fr = params.friction
    mocap = []
    # Each mocap body starts on its vertex (so the connect anchors coincide); the pre-roll then
    # moves the hands to ``hand_start`` and the helpers to ``helper_goals``.
    for name, pos, rgba in (
        ("hand_left", world[left_v], "0.85 0.2 0.2 1"),
        ("hand_right", world[right_v], "0.2 0.3 0.85 1"),
    ):
        mocap.append(
            f'<body name="{name}" mocap="true" pos="{_fmt(pos)}"><geom type="sphere" size="0.01" '
            f'contype="0" conaffinity="0" rgba="{rgba}"/></body>'
        )
    for i, v in enumerate(helpers):
        mocap.append(
            f'<body name="helper{i}" mocap="true" pos="{_fmt(world[v])}"><geom type="sphere" '
            f'size="0.005" contype="0" conaffinity="0" group="3" rgba="0.2 0.8 0.2 1"/></body>'
        )
    eq_attr = 'anchor="0 0 0" solref="0.008 1" solimp="0.99 0.999 0.001"'
    equalities = [
        f'<connect name="pinch_left" body1="hand_left" body2="cap_{left_v}" {eq_attr}/>',
        f'<connect name="pinch_right" body1="hand_right" body2="cap_{right_v}" {eq_attr}/>',
    ]
    equalities += [
        f'<connect name="helper{i}" body1="helper{i}" body2="cap_{v}" {eq_attr}/>'
        for i, v in enumerate(helpers)
    ]
    xml = f"""<mujoco model="knitcap-cloth">
<option integrator="discrete" solver="CG" tolerance="{params.solver_tolerance:.6g}"
        iterations="{params.solver_iterations}" cone="pyramidal" timestep="{params.timestep:.6g}"/>
<size memory="32M"/>
<visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/></visual>
<asset>
<texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.74 0.74 0.72" width="256"
         height="256"/>
<material name="grid" texture="grid" texrepeat="8 8"/>
{assets}</asset>
<worldbody>
<light pos="0.4 -0.6 {ground + 1.4:.4g}" dir="-0.4 0.6 -1" diffuse="0.8 0.8 0.8"/>
<light pos="-0.5 0.5 {ground + 1.2:.4g}" dir="0.5 -0.5 -1" diffuse="0.4 0.4 0.4"/>
<geom name="floor" type="plane" size="1 1 0.05" pos="0 0 {ground:.6g}" material="grid"
      friction="{fr:.6g} 0.005 0.0001"/>
<body name="head" pos="{_fmt(ellipsoid.center)}" quat="{_fmt(quat)}">
{head_geoms}</body>
{chr(10).join(mocap)}
<flexcomp name="cap" type="direct" dim="2" radius="{params.cap_radius:.6g}" mass="{params.cap_mass:.6g}"
          point="{_fmt(world)}" element="{" ".join(str(int(i)) for i in cap.triangles.ravel())}"
          rgba="0.75 0.12 0.15 1">
  <contact condim="3" friction="{fr:.6g}" solref="0.008 1" solimp="0.95 0.99 0.0001" selfcollide="none"/>
  <elasticity young="{params.cap_young:.6g}" poisson="{params.cap_poisson:.6g}"
              thickness="{params.cap_thickness:.6g}" elastic2d="both" damping="{params.cap_damping:.6g}"/>
</flexcomp>
</worldbody>
<equality>
{chr(10).join(equalities)}
</equality>
</mujoco>
"""
    return ModelLayout(
        xml=xml,
        cap=cap,
        pinch_vertices=(left_v, right_v),
        helper_vertices=helpers,
        helper_goals=goals,
        hand_start=np.asarray(hand_start, float),
        cap_start=world,
    )
