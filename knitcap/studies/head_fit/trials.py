"""One trial of the population study: a head placed, seen by a sensor, fitted (or refused), and
judged against the head's truth (:mod:`.subjects`)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.studies.head_fit.population import Placement
from knitcap.studies.head_fit.subjects import Subject, heading_error_deg, punch_holes


def render(subject: Subject, placement: Placement, sensor: str, frames: int = 1) -> tuple[Any, list[Any]]:
    """The placement's scene and its frames (``frames`` noise draws), holes punched as the spec says."""
    from knitcap.head.scene import render_scene

    scenes = [
        render_scene(
            subject.mesh,
            head_position=(placement.x, placement.y, 0.0),
            yaw_deg=placement.yaw_deg,
            seed=placement.seed + k,
            sensor=sensor,
        )
        for k in range(frames)
    ]
    rng = np.random.default_rng([placement.seed, 5])
    centre = np.array([placement.x, placement.y, 0.0])
    pts = [punch_holes(s.frame.points, subject.spec.holes, rng, centre) for s in scenes]
    return scenes[0], pts


def _truth_in_world(subject: Subject, m2w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, c = m2w[:3, :3], m2w[:3, 3]
    return subject.upper @ r.T + c, r @ subject.nose_tip + c, r @ np.array([0.0, 1.0, 0.0])


def run_population_trial(
    subject: Subject,
    placement: Placement,
    sensor: str,
    *,
    frames: int = 1,
    generations: int = 30,
    fit_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Render, fit and judge one placement; returns the trial's record (lengths mm, angles deg)."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.fusion import fuse_frames
    from knitcap.head.pipeline import fit_head

    scene, pts = render(subject, placement, sensor, frames)
    f = scene.frame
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
        "best_rmsd_mm": 1000 * subject.best_rmsd,
    }
    c0 = time.process_time()
    try:
        pc = cloud_from_points(fuse_frames(pts), viewpoint=f.viewpoint, source=subject.name)
        head = fit_head(pc, generations=generations, seed=placement.seed % 2**31 + 1, **(fit_options or {}))
    except KnitcapError as exc:
        rec.update(refused=True, reason=str(exc), cpu_s=time.process_time() - c0)
        return rec
    rec["cpu_s"] = time.process_time() - c0
    e = head.ellipsoid
    rmsd = float(np.sqrt(np.mean(e.signed_distance(upper) ** 2)))
    face = head.extra["face"]
    rec.update(
        refused=False,
        reason="",
        method=face["method"],
        confidence=face["confidence"],
        rmsd_true_mm=1000 * rmsd,
        ratio=rmsd / subject.best_rmsd,
        nose_error_mm=1000 * float(np.linalg.norm(head.nose_tip - nose_true)),
        heading_error_deg=heading_error_deg(e.v, v_true),
        a_mm=1000 * e.a,
        b_mm=1000 * e.b,
        rmsd_visible_mm=1000 * head.extra["rmsd_upper_head"],
        alpha_deg=math.degrees(e.angles[0]),
    )
    return rec


def face_candidate_rows(subject: Subject, placement: Placement, sensor: str) -> list[dict[str, Any]]:
    """The face candidates of one placement with their cues and labels, for fitting the face model:
    a candidate is right when its nose tip is within 15 mm and its direction within 10 degrees of
    the truth (never for a head turned away)."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.face import face_candidates
    from knitcap.head.segment import segment_head

    scene, pts = render(subject, placement, sensor)
    f = scene.frame
    _, nose_true, v_true = _truth_in_world(subject, f.mesh2world)
    pc = cloud_from_points(pts[0], viewpoint=f.viewpoint)
    try:
        seg = segment_head(pc.points, pc.viewpoint)
        cands = face_candidates(pc.points[seg.head_index], pc.viewpoint)
    except KnitcapError:
        return []
    rows = []
    for k, c in enumerate(cands):
        nose_err = 1000 * float(np.linalg.norm(c.nose_tip - nose_true))
        head_err = heading_error_deg(c.axis.d, v_true)
        right = (not placement.away) and nose_err <= 15.0 and head_err <= 10.0
        rows.append(
            {
                "subject": subject.name,
                "sensor": sensor,
                "placement": placement.index,
                "away": placement.away,
                "yaw_deg": placement.yaw_deg,
                "candidate": k,
                "right": right,
                "nose_error_mm": nose_err,
                "heading_error_deg": head_err,
                "paper_ncc": c.paper_ncc,
                **c.cues,
            }
        )
    return rows
