"""The symmetry plane turned about the skull's centre by mirroring the nose region
(knitcap.head.mirror): the objective against a brute-force reading of its definition, the pivot's
planes by their geometry, the search on a symmetric surface from a plane turned about the pivot,
and its place in find_face."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.head import mirror
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.face import find_face
from knitcap.head.mannequin import mannequin_mesh
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head


def _face_surface(yaw_deg: float, noise: float, seed: int, spacing: float = 0.003) -> tuple[np.ndarray, ...]:
    """A mirror-symmetric face-like surface (a sphere of 9 cm with a nose ridge and two eye
    sockets, symmetric about the plane x = 0 of its own frame) turned by ``yaw_deg`` about z, the
    points the camera at (0, 1 m, 0.3 m) sees (normal toward it), with Gaussian noise. Returns the
    points, the camera, the tip and the face direction's angle phi."""
    rng = np.random.default_rng(seed)
    u, w = np.meshgrid(np.arange(-0.08, 0.08, spacing), np.arange(-0.08, 0.08, spacing))
    x, z = u.ravel(), w.ravel()
    keep = x**2 + z**2 < 0.085**2
    x, z = x[keep], z[keep]
    r = 0.09
    y = np.sqrt(np.maximum(r**2 - x**2 - z**2, 0.0))
    y = y + 0.02 * np.exp(-(x**2) / (2 * 0.006**2) - (z + 0.01) ** 2 / (2 * 0.02**2))  # the nose
    for side in (-1.0, 1.0):  # the eye sockets
        y = y - 0.008 * np.exp(-((x - side * 0.033) ** 2 + (z - 0.025) ** 2) / (2 * 0.012**2))
    pts = np.stack([x, y, z], axis=1)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = pts @ rot.T
    cam = np.array([0.0, 1.0, 0.3])
    # what the camera sees of the sphere: the side facing it
    n = world / np.linalg.norm(world, axis=1, keepdims=True)
    seen = np.einsum("ij,ij->i", n, cam - world) > 0.15 * np.linalg.norm(cam - world, axis=1)
    world = world[seen] + rng.normal(0.0, noise, (int(seen.sum()), 3))
    tip = rot @ np.array([0.0, r + 0.02, -0.01])
    phi = math.atan2(*(rot @ np.array([0.0, 1.0, 0.0]))[[1, 0]])
    return world, cam, tip, phi


def _brute_force_score(points, tip, phi, offset, viewpoint, trim, clip, visible_deg, radius, max_points):
    """J of one plane read straight off the module docstring, with a full distance matrix."""
    p = np.asarray(points, float)
    near = p[np.linalg.norm(p - tip, axis=1) < radius]
    near = near[np.linspace(0, len(near) - 1, min(mirror.MAX_PARTNERS, len(near))).astype(int)]
    normals = []
    for x in near:
        nb = near[np.argsort(np.linalg.norm(near - x, axis=1))[: mirror.NORMAL_NEIGHBOURS]]
        _, _, vt = np.linalg.svd(nb - nb.mean(axis=0))
        normals.append(vt[-1])
    normals = np.array(normals)
    pick = np.linspace(0, len(near) - 1, min(max_points, len(near))).astype(int)
    about = p[np.linalg.norm(p - tip, axis=1) < radius + 0.04]  # the readings a ray may meet
    e = np.array([-math.sin(phi), math.cos(phi), 0.0])
    counted = []
    for i in pick:
        x, n = near[i], normals[i]
        g = (x - tip) @ e - offset
        m = x - 2 * g * e
        d = np.linalg.norm(near - m, axis=1)
        j = int(np.argmin(d))
        dist = min(abs((m - near[j]) @ normals[j]), clip) if d[j] < clip else clip
        if viewpoint is not None:
            n_cam = n if (viewpoint - x) @ n >= 0 else -n
            n_m = n_cam - 2 * (n_cam @ e) * e
            ray = viewpoint - m
            if n_m @ ray / np.linalg.norm(ray) <= math.cos(math.radians(visible_deg)):
                continue
            # a reading along the camera's ray through the image (chord between unit directions)
            u = (m - viewpoint) / np.linalg.norm(m - viewpoint)
            w = (about - viewpoint) / np.linalg.norm(about - viewpoint, axis=1, keepdims=True)
            if np.min(np.linalg.norm(w - u, axis=1)) >= mirror.RAY_GAP:
                continue
        counted.append(dist)
    if len(counted) < mirror.MIN_COUNTED:
        return clip**2
    counted = np.sort(counted)
    k = max(1, int(trim * len(counted)))
    return float(np.mean(counted[:k] ** 2))


@settings(max_examples=15, deadline=None)
@given(
    yaw=st.floats(-25.0, 25.0),
    dphi=st.floats(-10.0, 10.0),
    offset=st.floats(-0.01, 0.01),
    trim=st.floats(0.3, 1.0),
    seen=st.booleans(),
)
def test_the_score_is_its_definition_read_by_brute_force(yaw, dphi, offset, trim, seen):
    pts, cam, tip, phi = _face_surface(yaw, 0.001, 1, spacing=0.004)
    vp = cam if seen else None
    phi_c = phi + math.radians(dphi)
    got = mirror.mirror_scores(pts, tip, [phi_c], [offset], viewpoint=vp, trim=trim, max_points=60)[0]
    want = _brute_force_score(
        pts, tip, phi_c, offset, vp, trim, mirror.CLIP, mirror.VISIBLE_DEG, mirror.RADIUS, 60
    )
    assert got == pytest.approx(want, rel=1e-9, abs=1e-15)


@settings(max_examples=50, deadline=None)
@given(
    tip=st.tuples(*(st.floats(-1.0, 1.0),) * 3),
    phi=st.floats(-math.pi, math.pi),
    turn=st.floats(-20.0, 20.0),
    pivot=st.floats(0.01, 0.2),
)
def test_the_pivot_s_planes_pass_through_the_pivot_line_at_their_angle(tip, phi, turn, pivot):
    t = np.array(tip)
    ph, off = mirror.pivot_planes(t, phi, [0.0, turn], pivot)
    centre = t - pivot * np.array([math.cos(phi), math.sin(phi), 0.0])
    assert ph[0] == phi and off[0] == pytest.approx(0.0, abs=1e-12)
    assert ph[1] == pytest.approx(phi + math.radians(turn), abs=1e-12)
    e = np.array([-math.sin(ph[1]), math.cos(ph[1]), 0.0])
    # the pivot line's points, at any height, lie on the turned plane (x - tip) . e = offset
    for z in (-0.3, 0.0, 0.4):
        assert (centre + np.array([0.0, 0.0, z]) - t) @ e == pytest.approx(off[1], abs=1e-12)


@settings(max_examples=12, deadline=None)
@given(
    yaw=st.floats(-25.0, 25.0),
    turn=st.floats(-9.0, 9.0),
    seed=st.integers(0, 10_000),
)
def test_a_plane_turned_about_the_skull_s_centre_is_turned_back(yaw, turn, seed):
    """The face-like surface's symmetry plane turned by up to 9 degrees about the vertical line
    11 cm behind its nose tip (its sphere's centre, where a sphere's mirror planes all cross), the
    tip moved with it: the search turns it back to within 2 degrees (60 random draws: median 0.3,
    largest 1.0, one of four hand-picked ones 1.5), never scoring worse."""
    pts, cam, tip, phi = _face_surface(yaw, 0.001, seed)
    start_phi = phi + math.radians(turn)
    centre = tip - 0.11 * np.array([math.cos(phi), math.sin(phi), 0.0])  # the sphere's centre
    # the tip on the turned plane, as the paper's plane puts it: 11 cm in front of the centre
    start_tip = centre + 0.11 * np.array([math.cos(start_phi), math.sin(start_phi), 0.0])
    res = mirror.refine_symmetry_plane(pts, start_tip, start_phi, viewpoint=cam, pivot=0.11)
    err = abs((math.degrees(res.phi - phi) + 180) % 360 - 180)
    assert err < 2.0, (err, res)
    start = mirror.mirror_scores(pts, start_tip, [start_phi], [0.0], viewpoint=cam)[0]
    assert res.score**2 <= start * (1 + 1e-12)
    assert res.score_start**2 == pytest.approx(start, rel=1e-12)


def test_too_few_points_leave_the_plane_as_chosen():
    pts, cam, tip, phi = _face_surface(10.0, 0.001, 0, spacing=0.02)
    res = mirror.refine_symmetry_plane(pts, tip, phi, viewpoint=cam)
    assert res.n_points == 0 and res.phi == phi and res.offset == 0.0
    # the head file's record stays valid JSON: no NaN where nothing was scored
    import json

    rec = res.to_dict(phi)
    assert rec["score_mm"] is None and rec["score_start_mm"] is None and rec["turn_deg"] == 0.0
    json.dumps(rec, allow_nan=False)


@pytest.mark.parametrize(("trim", "clip"), [(0.0, 0.01), (1.5, 0.01), (0.5, 0.0), (0.5, -1.0)])
def test_impossible_parameters_are_refused(trim, clip):
    pts, _cam, tip, phi = _face_surface(0.0, 0.001, 0)
    with pytest.raises(ValueError, match=r"trim|clip"):
        mirror.refine_symmetry_plane(pts, tip, phi, trim=trim, clip=clip)
    with pytest.raises(ValueError, match=r"trim|clip"):
        mirror.mirror_scores(pts, tip, [phi], [0.0], trim=trim, clip=clip)


def test_turns_need_a_step_and_scores_one_offset_per_angle():
    pts, _cam, tip, phi = _face_surface(0.0, 0.001, 0)
    with pytest.raises(ValueError, match="step"):
        mirror.refine_symmetry_plane(pts, tip, phi, step_deg=0.0)
    with pytest.raises(ValueError, match="one offset per angle"):
        mirror.mirror_scores(pts, tip, [phi, phi], [0.0])


@pytest.fixture(scope="module")
def mannequin():
    return mannequin_mesh(table=True)


@pytest.mark.parametrize(
    ("yaw", "sensor", "seed"), [(20.0, "kinect1", 3), (-20.0, "kinect1", 2), (18.0, "kinect2", 4)]
)
def test_find_face_refines_the_chosen_plane_and_says_so(mannequin, yaw, sensor, seed):
    """On the default mannequin turned 18-20 degrees, the plane after the refinement lies within
    2 degrees of the mesh's symmetry plane and the nose tip within 5 mm of the mesh's; the record
    of the refinement is in the face's dictionary; ``mirror=False`` is the plane as chosen."""
    f = render_scene(mannequin, yaw_deg=yaw, seed=seed, sensor=sensor).frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    pts = pc.points[segment_head(pc.points, pc.viewpoint).head_index]
    v_true = f.mesh2world[:3, :3] @ np.array([0.0, 1.0, 0.0])
    nose_true = f.mesh2world[:3, :3] @ np.array([0.0, 0.112, -0.035]) + f.mesh2world[:3, 3]
    on = find_face(pts, pc.viewpoint)
    off = find_face(pts, pc.viewpoint, mirror=False)
    rec = on.to_dict()["mirror"]
    assert rec is not None and off.to_dict()["mirror"] is None
    assert on.chosen == off.chosen and on.confidence == off.confidence  # the decision is made before
    turn = (math.degrees(on.symmetry.phi - off.symmetry.phi) + 180) % 360 - 180
    assert turn == pytest.approx(rec["turn_deg"], abs=1e-9)
    assert math.degrees(math.acos(np.clip(on.symmetry.v @ v_true, -1, 1))) < 2.0
    assert np.linalg.norm(on.symmetry.nose_tip - nose_true) < 0.005
    # the plane passes through the nose tip it reports (to the half-column the range image has)
    assert abs((on.symmetry.nose_tip - on.symmetry.plane_point) @ on.symmetry.normal) < 0.0016
