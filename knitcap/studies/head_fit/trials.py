"""One trial of the population study: a head placed, seen by a sensor, fitted (or refused), and
judged against the head's truth (:mod:`.subjects`)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.head.camera import DepthFrame
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS
from knitcap.studies.head_fit.cache import StudyCache, frame_key
from knitcap.studies.head_fit.population import Placement
from knitcap.studies.head_fit.subjects import Subject, heading_error_deg, punch_holes, tilt_error_deg


def camera_of(placement: Placement) -> np.ndarray:
    """The camera pose (4 x 4, camera to world) that sees ``placement``: the paper's set-up at the
    placement's distance and elevation, looking at the table's centre."""
    from knitcap.head.camera import default_camera_pose

    return default_camera_pose(
        distance=placement.camera_distance_m, elevation_deg=placement.camera_elevation_deg
    )


def frame_from_depth(
    depth: np.ndarray, sensor: str, mesh2world: np.ndarray, camera2world: np.ndarray
) -> DepthFrame:
    """The frame of a depth image (float32 as the study stores it) seen by ``sensor`` from
    ``camera2world`` (:func:`camera_of` the placement): points back-projected through the pixel
    centres as :func:`knitcap.head.sensors.render_depth` does."""
    from knitcap.head.camera import pixel_rays
    from knitcap.head.sensors import get_sensor

    intr = get_sensor(sensor).intrinsics
    cam = np.asarray(camera2world, float)
    z = np.asarray(depth, np.float32).astype(float)
    local = pixel_rays(intr) * z.reshape(-1, 1)
    world = local @ cam[:3, :3].T + cam[:3, 3]
    return DepthFrame(world.reshape(*z.shape, 3), z, cam, np.asarray(mesh2world, float), intr)


def render(
    subject: Subject, placement: Placement, sensor: str, frames: int = 1, cache: StudyCache | None = None
) -> tuple[DepthFrame, list[np.ndarray]]:
    """The placement's first frame and the points of its ``frames`` frames (noise seeds
    ``placement.seed + k``), holes punched as the spec says. Each frame's depth image goes through
    float32 and ``cache`` (:mod:`.cache`), so that cached and fresh frames are the same."""
    from knitcap.head.camera import placement as pose_of
    from knitcap.head.scene import render_scene

    m2w = pose_of(np.array([placement.x, placement.y, 0.0]), math.radians(placement.yaw_deg))
    if not subject.key:  # a subject made outside build_subject has no key to cache it under
        cache = None
    cam = camera_of(placement)
    out: list[DepthFrame] = []
    for k in range(frames):
        key = frame_key(subject.key, placement, sensor, k)
        stored = None if cache is None else cache.load("frame", key, ("depth",))
        if stored is None:
            scene = render_scene(
                subject.mesh,
                head_position=(placement.x, placement.y, 0.0),
                yaw_deg=placement.yaw_deg,
                seed=placement.seed + k,
                sensor=sensor,
                camera2world=cam,
            )
            depth = scene.frame.depth.astype(np.float32)
            if cache is not None:
                cache.store("frame", key, {"depth": depth})
        else:
            depth = stored["depth"]
        out.append(frame_from_depth(depth, sensor, m2w, cam))
    rng = np.random.default_rng([placement.seed, 5])
    centre = np.array([placement.x, placement.y, 0.0])
    pts = [punch_holes(f.points, subject.spec.holes, rng, centre) for f in out]
    return out[0], pts


def _truth_in_world(subject: Subject, m2w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, c = m2w[:3, :3], m2w[:3, 3]
    return subject.upper @ r.T + c, r @ subject.nose_tip + c, r @ np.array([0.0, 1.0, 0.0])


#: A fit's nose counts as in the data when the sensor has at least NOSE_SEEN_READINGS readings
#: within NOSE_SEEN_RADIUS (m) of the true tip: on the report population the fits whose nose lay
#: in one of the population's holes had 0-6 readings within 1 cm, those with the nose seen 8-51.
NOSE_SEEN_RADIUS = 0.01
NOSE_SEEN_READINGS = 5


def nose_readings(cloud: np.ndarray, nose_true: np.ndarray) -> int:
    """The readings of ``cloud`` (any shape ending in 3, NaN where none) within
    :data:`NOSE_SEEN_RADIUS` of ``nose_true``: how much of the nose the sensor saw (0 where a
    hole lies over it)."""
    xyz = np.asarray(cloud, float).reshape(-1, 3)
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    dist = np.linalg.norm(xyz - np.asarray(nose_true, float), axis=1)
    return int(np.count_nonzero(dist < NOSE_SEEN_RADIUS))


def run_population_trial(
    subject: Subject,
    placement: Placement,
    sensor: str,
    *,
    frames: int = 1,
    generations: int = GENERATIONS,
    max_generations: int | None = MAX_GENERATIONS,
    fit_options: dict[str, Any] | None = None,
    cache: StudyCache | None = None,
) -> dict[str, Any]:
    """Render, fit and judge one placement; returns the trial's record (lengths mm, angles deg).
    The budget is ``generations`` and ``max_generations``, never in ``fit_options``."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.fusion import fuse_frames
    from knitcap.head.pipeline import fit_head

    budget = sorted({"generations", "max_generations"} & set(fit_options or {}))
    if budget:
        raise KnitcapError(
            f"give the budget ({', '.join(budget)}) as the settings' own, not in the fit options"
        )
    f, pts = render(subject, placement, sensor, frames, cache)
    upper, nose_true, v_true = _truth_in_world(subject, f.mesh2world)
    rec: dict[str, Any] = {
        "subject": subject.name,
        "kind": subject.spec.kind,
        "sensor": sensor,
        "frames": frames,
        "placement": placement.index,
        "yaw_deg": placement.yaw_deg,
        "x": placement.x,
        "y": placement.y,
        "away": placement.away,
        "camera_distance_m": placement.camera_distance_m,
        "camera_elevation_deg": placement.camera_elevation_deg,
        "best_rmsd_mm": 1000 * subject.best_rmsd,
    }
    # the fit's own thread: the renderer's worker threads spin on for a while after a cast and
    # would add about 0.1 s of another core to the process's CPU time (the fit is single-threaded)
    c0 = time.thread_time()
    try:
        fused = fuse_frames(pts)  # part of the fit from several frames: timed
        count_start = time.thread_time()
        rec["nose_readings"] = nose_readings(fused, nose_true)
        c0 += time.thread_time() - count_start  # the study's count is not the fit's time
        pc = cloud_from_points(fused, viewpoint=f.viewpoint, source=subject.name)
        head = fit_head(
            pc, generations=generations, max_generations=max_generations, seed=placement.seed % 2**31 + 1,
            **(fit_options or {}),
        )  # fmt: skip
    except KnitcapError as exc:
        rec.update(refused=True, reason=str(exc), cpu_s=time.thread_time() - c0)
        return rec
    rec["cpu_s"] = time.thread_time() - c0
    e = head.ellipsoid
    rmsd = float(np.sqrt(np.mean(e.signed_distance(upper) ** 2)))
    face = head.extra["face"]
    tri = head.extra.get("triaxial")
    rim_deg = head.extra["fit"].get("rim_incidence_deg")
    # the nose's error in the head's own frame (the mesh's: x towards the head's right, y forward,
    # z up): where the nose went, not only how far
    lateral, forward, up = (1000 * (f.mesh2world[:3, :3].T @ (head.nose_tip - nose_true))).tolist()
    rec.update(
        refused=False,
        reason="",
        method=face["method"],
        confidence=face["confidence"],
        face_angle_deg=face["angle_to_camera_deg"],
        rmsd_true_mm=1000 * rmsd,
        ratio=rmsd / subject.best_rmsd,
        nose_error_mm=1000 * float(np.linalg.norm(head.nose_tip - nose_true)),
        nose_error_lateral_mm=lateral,
        nose_error_forward_mm=forward,
        nose_error_up_mm=up,
        heading_error_deg=heading_error_deg(e.v, v_true),
        # the fit's warning that the nose may be in a hole of the data (knitcap.head.nose_hole)
        nose_hidden=bool(face["nose_hole"]["nose_may_be_hidden"]),
        hidden_ahead_mm=math.nan
        if face["nose_hole"]["hidden_ahead_mm"] is None
        else face["nose_hole"]["hidden_ahead_mm"],
        a_mm=1000 * e.a,
        b_mm=1000 * e.b,
        # the refinement's triaxial head (b the length, c the height) before the spheroid was taken
        # from it (knitcap.head.upper_spheroid), and the rim's incidence (knitcap.head.rim)
        triaxial_b_mm=1000 * tri["semi_axes"][1] if tri is not None else math.nan,
        triaxial_c_mm=1000 * tri["semi_axes"][2] if tri is not None else math.nan,
        rim_incidence_deg=math.nan if rim_deg is None else rim_deg,
        rmsd_visible_mm=1000 * head.extra["rmsd_upper_head"],
        alpha_deg=math.degrees(e.angles[0]),
        # the tilt against the head's own up: alpha of a head standing upright is 0 (the study's
        # placements turn a head about the vertical only)
        tilt_error_deg=tilt_error_deg(e.w, f.mesh2world),
        # the refinement's budget used: CMA-ES's generations, and whether it had converged
        generations_run=int(head.extra["fit"]["generations_run"]),
        converged=head.extra["fit"]["converged"],
    )
    return rec


def face_candidate_rows(
    subject: Subject, placement: Placement, sensor: str, cache: StudyCache | None = None
) -> list[dict[str, Any]]:
    """The face candidates of one placement with their cues and labels, for fitting the face model:
    a candidate is right when its nose tip is within 15 mm and its direction within 10 degrees of
    the truth (never for a head turned away)."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.face import face_candidates
    from knitcap.head.pipeline import face_search_points
    from knitcap.head.segment import segment_head
    from knitcap.head.symmetry import nose_on_axis

    f, pts = render(subject, placement, sensor, cache=cache)
    _, nose_true, v_true = _truth_in_world(subject, f.mesh2world)
    pc = cloud_from_points(pts[0], viewpoint=f.viewpoint)
    try:
        seg = segment_head(pc.points, pc.viewpoint)
        face_pts = face_search_points(pc, seg.head_index, pc.viewpoint)[0]  # as fit_head's face search
        cands = face_candidates(face_pts, pc.viewpoint)
    except KnitcapError:
        return []
    rows = []
    for k, c in enumerate(cands):
        nose_err = 1000 * float(np.linalg.norm(c.nose_tip - nose_true))
        try:  # the nose the paper's path takes on this axis (its best template row)
            paper_nose = nose_on_axis(face_pts, c.axis, c.paper_row)
            paper_err = 1000 * float(np.linalg.norm(paper_nose - nose_true))
        except KnitcapError:
            paper_err = math.nan
        head_err = heading_error_deg(c.axis.d, v_true)
        right = (not placement.away) and nose_err <= 15.0 and head_err <= 10.0
        rows.append(
            {
                "subject": subject.name,
                "sensor": sensor,
                "placement": placement.index,
                "away": placement.away,
                "yaw_deg": placement.yaw_deg,
                "camera_distance_m": placement.camera_distance_m,
                "camera_elevation_deg": placement.camera_elevation_deg,
                "candidate": k,
                "right": right,
                "nose_error_mm": nose_err,
                "paper_nose_error_mm": paper_err,
                "heading_error_deg": head_err,
                "paper_ncc": c.paper_ncc,
                "q": c.axis.q,
                "phi": c.axis.phi,
                "forward": c.forward,
                "breadth_deg": c.breadth_deg,
                **c.cues,
            }
        )
    return rows
