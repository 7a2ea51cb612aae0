"""The eye-uncovering motion of paper §VIII in the cloth world (knitcap.worlds.cloth.uncover)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.policy.spline import Policy
from knitcap.worlds.cloth.head import ellipsoid_head
from knitcap.worlds.cloth.model import cap_mesh
from knitcap.worlds.cloth.params import ClothParams
from knitcap.worlds.cloth.uncover import (
    UncoverParams,
    covered_mask,
    eye_points,
    finger_spec,
    grasp_point,
    overpull_trajectory,
    uncover_eyes,
    uncover_from_state,
)

#: A constant path inside the default head's success band (docs/cloth-world.md: perfect at 0.75).
GOOD_PHI = 0.75


def _draped_cap(ellipsoid: Ellipsoid, rng: np.random.Generator) -> tuple[object, np.ndarray]:
    """The cap's mesh draped over the head: each vertex pushed radially onto 1.03 x the ellipsoid,
    the cap tilted a little at random, vertices jittered; world coordinates."""
    cap = cap_mesh(ClothParams())
    d = cap.points - np.array([0.0, 0.0, 0.03])
    tilt = rng.normal(scale=0.25, size=3)
    from scipy.spatial.transform import Rotation

    d = d @ Rotation.from_rotvec(tilt).as_matrix().T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1.0 / np.sqrt(np.sum((d / ellipsoid.semi_axes) ** 2, axis=1))
    local = d * (1.03 * r)[:, None] + rng.normal(scale=0.002, size=d.shape)
    return cap, ellipsoid.to_world(local)


def _brute_force_grasp(ellipsoid: Ellipsoid, cap: object, world: np.ndarray) -> np.ndarray | None:
    """The highest point of the fabric on the plane u = 0 at v >= 0, by dense sampling: every
    triangle's cut segment with the plane (found edge by edge in Python) sampled at 2001 points."""
    local = ellipsoid.to_local(world)
    best = None
    for tri in cap.triangles:  # type: ignore[attr-defined]
        cuts = []
        for i, j in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            p, q = local[i], local[j]
            if p[0] * q[0] < 0:
                cuts.append(p + p[0] / (p[0] - q[0]) * (q - p))
        if len(cuts) != 2:
            continue
        seg = cuts[0] + np.linspace(0.0, 1.0, 2001)[:, None] * (cuts[1] - cuts[0])
        face = seg[seg[:, 1] >= 0]
        if len(face) and (best is None or face[:, 2].max() > best[2]):
            best = face[int(np.argmax(face[:, 2]))]
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grasp_point_is_the_highest_cut_with_the_symmetry_plane(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ell = Ellipsoid.from_angles(np.array([0.1, -0.2, 0.3]), 0.1, -0.05, 0.4, np.array([0.08, 0.1, 0.11]))
    cap, world = _draped_cap(ell, rng)
    grasp = grasp_point(ell, cap, world)
    assert grasp is not None
    # on the symmetry plane (u = 0), on the face side, inside the triangle it names
    assert abs(grasp.point[0]) < 1e-12 and grasp.point[1] >= 0
    local = ell.to_local(world)
    corners = local[list(grasp.triangle)]
    bary = np.linalg.lstsq(np.vstack([corners.T, np.ones(3)]), np.append(grasp.point, 1.0), rcond=None)[0]
    assert np.all(bary >= -1e-9)
    np.testing.assert_allclose(bary @ corners, grasp.point, atol=1e-9)
    assert grasp.vertex in grasp.triangle
    assert np.linalg.norm(local[grasp.vertex] - grasp.point) == pytest.approx(
        np.min(np.linalg.norm(corners - grasp.point, axis=1))
    )
    # the highest such point, against a brute-force search over the fabric
    best = _brute_force_grasp(ell, cap, world)
    assert best is not None
    assert best[2] <= grasp.point[2] + 1e-12
    assert best[2] >= grasp.point[2] - 2e-5
    assert np.linalg.norm(best - grasp.point) < 1e-4


def test_no_grasp_without_fabric_on_the_face_side() -> None:
    ell = Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, np.array([0.08, 0.1, 0.11]))
    cap = cap_mesh(ClothParams())
    behind = cap.points * 0.3 + np.array([0.0, -0.3, 0.0])  # all on the back side (v < 0)
    assert grasp_point(ell, cap, behind) is None


@pytest.mark.parametrize(
    "changes",
    [
        {"angle": math.nan},
        {"angle": 2.0},
        {"angle": -math.pi / 2},
        {"length": 0.0},
        {"length": 0.5},
        {"speed": -0.1},
        {"slip_force": 0.0},
        {"hold_time": -1.0},
        {"threshold": 1.5},
        {"cover_gap": 0.0},
        {"points_per_eye": 2},
        {"angle": "steep"},
        {"length": True},
        {"nonsense": 1.0},
    ],
)
def test_bad_parameters_raise(changes: dict) -> None:
    with pytest.raises(KnitcapError) as info:
        UncoverParams().with_changes(**changes)
    assert "\n" not in str(info.value)


def test_bad_inputs_raise() -> None:
    with pytest.raises(KnitcapError):
        uncover_eyes("not a world", Policy(np.full(6, GOOD_PHI)))
    with pytest.raises(KnitcapError, match="does not parse"):
        finger_spec("<mujoco", 3, np.zeros(3))


def test_pull_direction_points_back_and_up() -> None:
    ell = Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, np.array([0.08, 0.1, 0.11]))
    d = UncoverParams(angle=math.radians(30)).direction(ell)
    np.testing.assert_allclose(d, [0.0, -math.cos(math.radians(30)), 0.5], atol=1e-12)


def test_eye_points_and_coverage_on_a_synthetic_cap() -> None:
    ell = Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, np.array([0.08, 0.1, 0.11]))
    shape = ellipsoid_head(ell.semi_axes)
    pts, nrm = eye_points(ell, shape, 60)
    assert 100 <= len(pts) <= 160
    np.testing.assert_allclose(np.sum((pts / ell.semi_axes) ** 2, axis=1), 1.0, atol=1e-9)
    assert np.all(pts[:, 1] > 0.08) and np.all(np.abs(pts[:, 2]) < 0.012)  # on the face, at eye level
    assert np.all(np.sum(nrm * pts, axis=1) > 0)
    cap, world = _draped_cap(ell, np.random.default_rng(5))
    local = ell.to_local(world)
    # a cap pulled down over the whole head covers the eyes; lifted 15 cm it covers nothing
    low = local - np.array([0.0, 0.0, 0.06])
    d = low / np.linalg.norm(low, axis=1, keepdims=True)
    r = 1.0 / np.sqrt(np.sum((d / ell.semi_axes) ** 2, axis=1))
    low = d * (1.02 * r)[:, None]
    kw = {"gap": 0.02, "below": 0.003, "radius": 0.003}
    assert covered_mask(pts, nrm, cap, low, **kw).mean() == 1.0
    assert covered_mask(pts, nrm, cap, local + np.array([0.0, 0.0, 0.15]), **kw).mean() == 0.0


def test_eye_points_on_the_mannequin_collider() -> None:
    from knitcap.head.mannequin import SEMI_AXES, mannequin_mesh
    from knitcap.worlds.cloth.head import mesh_head

    shape = mesh_head(mannequin_mesh(1.0, ears=True, neck=True, base=False, subdivisions=4), z_min=-0.2)
    ell = Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, np.asarray(SEMI_AXES))
    pts, nrm = eye_points(ell, shape, 40)
    radius = np.linalg.norm(pts, axis=1)
    assert np.all((radius > 0.085) & (radius < 0.11))  # on the face, about b = 0.10 m from C
    assert np.all(pts[:, 1] > 0.07)
    assert np.all(np.einsum("ij,ij->i", nrm, pts / radius[:, None]) > 0.3)


# ------------------------------------------------------------------------------ in the cloth world
@pytest.fixture(scope="module")
def world():
    from knitcap.worlds.cloth.world import ClothWorld

    w = ClothWorld.from_params(workers=0, variability="none")
    yield w
    w.close()


def test_the_finger_is_added_with_mjspec(world) -> None:
    import mujoco

    sim = world.sim
    model = finger_spec(sim.layout.xml, 7, sim.layout.cap_start[7]).compile()
    assert (model.nq, model.nv) == (sim.model.nq, sim.model.nv)
    assert model.nmocap == sim.model.nmocap + 1 and model.neq == sim.model.neq + 1
    finger = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "uncover_finger")
    cap7 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "cap_7")
    assert model.eq_obj1id[-1] == finger and model.eq_obj2id[-1] == cap7 and model.eq_active0[-1] == 0
    assert model.body_mocapid[finger] == model.nmocap - 1


def test_a_good_path_leaves_the_eyes_free_and_the_motion_keeps_the_cap_on(world) -> None:
    params = UncoverParams(angle=math.radians(20), length=0.04)
    res = uncover_eyes(world, Policy(np.full(6, GOOD_PHI)), params)
    assert res.outcome is not None and res.outcome.succeeded
    assert res.performed and res.grasp_vertex is not None
    # the simulated cap climbs above the eyes while it settles (see docs/eye-uncovering.md)
    assert res.covered_before <= 0.1
    assert res.eyes_uncovered and res.on_head_after and res.success
    out = res.with_outcome()
    assert out is not None and out.label == res.outcome.label
    assert out.details["eye_coverage_after"] == res.covered_after and out.details["uncover_success"]


def test_the_motion_uncovers_eyes_of_an_overpulled_cap(world) -> None:
    from knitcap.worlds.cloth.variability import NOMINAL

    sim = world.sim
    traj = overpull_trajectory(world.trajectory(Policy(np.full(6, GOOD_PHI))), sim.ellipsoid, depth=0.05)
    outcome = world.run(sim, traj, GOOD_PHI, NOMINAL)
    assert outcome.succeeded
    state = np.array(sim.data.flexvert_xpos)
    params = UncoverParams(angle=math.radians(20), length=0.06)
    res = uncover_from_state(sim, params)
    assert res.performed and not res.slipped
    # the grasp lies on the symmetry plane, on the face side, and is the highest cut there
    grasp_local = sim.ellipsoid.to_local(res.grasp_point[None, :])[0]
    assert abs(grasp_local[0]) < 1e-9 and grasp_local[1] > 0
    best = _brute_force_grasp(sim.ellipsoid, sim.layout.cap, state)
    assert best[2] <= grasp_local[2] + 1e-12 and np.linalg.norm(best - grasp_local) < 1e-4
    # the cap covered the eyes; the motion lowers the coverage; success is exactly the criterion
    assert res.covered_before >= 0.5
    assert res.covered_after < res.covered_before
    assert res.success == (res.on_head_after and res.covered_after <= params.threshold)
    # the world's own state is untouched, and the motion is deterministic
    np.testing.assert_array_equal(np.array(sim.data.flexvert_xpos), state)
    again = uncover_from_state(sim, params)
    assert again.covered_after == res.covered_after and again.peak_force == res.peak_force
    # grasping on another (perceived) head's symmetry plane: the grasp lies on that plane
    from scipy.spatial.transform import Rotation

    e = sim.ellipsoid
    turned = Ellipsoid.from_rotation(
        e.center + np.array([0.004, 0.0, 0.0]), e.head2world @ Rotation.from_rotvec([0, 0, 0.05]).as_matrix(),
        e.semi_axes,
    )  # fmt: skip
    other = uncover_from_state(sim, params, grasp_ellipsoid=turned)
    assert other.performed and abs(turned.to_local(other.grasp_point[None, :])[0][0]) < 1e-9


def test_no_motion_after_a_slip(world) -> None:
    res = uncover_eyes(world, Policy(np.full(6, 0.3)), UncoverParams())
    assert not res.performed and not res.success and "slipped" in res.reason
