"""The faces a population run refused, fitted again with their true face direction (--face-toward):
what a user who knows where the face looks gets (docs/head-model.md, (b)).

    .venv/bin/python scripts/head_fit_refused_toward.py docs/results/head-fit-population [--seed 0]

Reads the run's ``population-trials.csv``, renders each refused face (|yaw| <= 25 degrees, not
turned away) again from the study's cache, and prints per frame: the readings within 2 cm of the
true nose tip, then the fit with ``face_toward`` the true face direction: its method, confidence,
nose-tip error and the ratio of its true upper-head RMSD to the best spheroid's; then the medians.
``--seed`` must be the run's (0 for the reported population); a run with ``--camera-spread`` is
rendered from its placements' cameras (read from its ``population-summary.json``).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the --out folder of knitcap study head-fit --population")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from knitcap.errors import KnitcapError
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.pipeline import fit_head
    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit import trials as T
    from knitcap.studies.head_fit.cache import StudyCache, default_cache_dir
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.study import PopulationSettings, specs_of
    from knitcap.studies.head_fit.subjects import build_subject

    with open(args.run / "population-trials.csv", newline="") as fh:
        rows = [
            r
            for r in csv.DictReader(fh)
            if r["refused"] == "True" and r["away"] == "False" and abs(float(r["yaw_deg"])) <= 25.0
        ]
    import json

    summary = args.run / "population-summary.json"
    settings = json.loads(summary.read_text())["settings"] if summary.exists() else {}
    spread = bool(settings.get("camera_spread"))
    s = PopulationSettings(
        population="report", seed=args.seed, scan_path=str(default_scan_path()), camera_spread=spread
    )
    specs = specs_of(s)
    cache = StudyCache(default_cache_dir())
    index = {sp.name: i for i, sp in enumerate(specs)}
    noses, ratios = [], []
    for r in rows:
        i = index[r["subject"]]
        subj = build_subject(specs[i], s.scan_path, seed=i, cache=cache)
        every = placements(i, s.placements, s.away, s.seed, s.population, s.camera_spread)
        pl = next(p for p in every if p.index == int(r["placement"]))
        frame, pts = T.render(subj, pl, r["sensor"], 1, cache)
        upper, nose_true, v_true = T._truth_in_world(subj, frame.mesh2world)
        flat = pts[0].reshape(-1, 3)
        near = int(np.sum(np.linalg.norm(flat[np.all(np.isfinite(flat), axis=1)] - nose_true, axis=1) < 0.02))
        pc = cloud_from_points(pts[0], viewpoint=frame.viewpoint)
        label = f"{r['subject']} {r['sensor']:7s} placement {r['placement']:>2s}  readings < 2 cm of the tip"
        label += f" {near:4d}"
        try:
            head = fit_head(pc, seed=pl.seed % 2**31 + 1, face_toward=v_true)
        except KnitcapError as exc:
            print(f"{label}  refused: {exc}")
            continue
        rmsd = float(np.sqrt(np.mean(head.ellipsoid.signed_distance(upper) ** 2)))
        nose = 1000 * float(np.linalg.norm(head.nose_tip - nose_true))
        noses.append(nose)
        ratios.append(rmsd / subj.best_rmsd)
        face = head.extra["face"]
        print(
            f"{label}  {face['method']:8s} confidence {face['confidence']:.2f}  nose {nose:5.1f} mm  "
            f"ratio {ratios[-1]:.2f}"
        )
    if noses:
        print(
            f"{len(noses)} of {len(rows)} fitted; nose median {np.median(noses):.1f} mm "
            f"({min(noses):.1f}-{max(noses):.1f}), ratio median {np.median(ratios):.2f} "
            f"({min(ratios):.2f}-{max(ratios):.2f})"
        )


if __name__ == "__main__":
    main()
