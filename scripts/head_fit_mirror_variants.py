"""How the mirror step's pivot, radius and trim were chosen (knitcap.head.mirror): on the tuning
population's face frames only, the face planes' angle error against the truth, per sensor, for the
plane as the face finder chose it and for each variant of ``refine_symmetry_plane``.

    .venv/bin/python scripts/head_fit_mirror_variants.py [--workers 2] [--out OUT.csv]

Each frame is rendered (or read from the study's cache) as ``knitcap study head-fit --population
--which tuning --mannequins 20 --scans 10 --placements 4 --away 1`` renders it; the face is found
with ``mirror=False`` and each variant then turns its plane. Also printed: where the chosen plane
crosses the true one (the distance behind the nose tip) on the frames where it is more than
2 degrees off, which is what the pivot stands for.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

VARIANTS: dict[str, dict[str, float]] = {
    "pivot 8.5 cm, radius 5 cm, trim 0.8 (kept)": {},
    "radius 4 cm": {"radius": 0.04},
    "radius 6 cm": {"radius": 0.06},
    "radius 7 cm": {"radius": 0.07},
    "trim 0.6": {"trim": 0.6},
    "trim 0.4": {"trim": 0.4},
    "pivot 7 cm": {"pivot": 0.07},
    "pivot 10 cm": {"pivot": 0.10},
}


def _head(task: tuple[Any, int, Any]) -> list[dict[str, Any]]:
    from knitcap.errors import KnitcapError
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.face import find_face
    from knitcap.head.mirror import refine_symmetry_plane
    from knitcap.head.pipeline import face_search_points
    from knitcap.head.segment import segment_head
    from knitcap.studies.head_fit.cache import StudyCache
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.subjects import build_subject
    from knitcap.studies.head_fit.trials import _truth_in_world, render

    spec, index, s = task
    cache = StudyCache(s.cache_dir)
    subject = build_subject(spec, s.scan_path, seed=index, cache=cache)
    rows = []
    for pl in placements(index, s.placements, s.away, s.seed, s.population):
        if pl.away:
            continue
        for sensor in s.sensors:
            f, pts = render(subject, pl, sensor, cache=cache)
            _, nose, v = _truth_in_world(subject, f.mesh2world)
            pc = cloud_from_points(pts[0], viewpoint=f.viewpoint)
            try:
                seg = segment_head(pc.points, pc.viewpoint)
                fp = face_search_points(pc, seg.head_index, pc.viewpoint)[0]
                face = find_face(fp, pc.viewpoint, mirror=False)
            except KnitcapError:
                continue
            truth = math.atan2(v[1], v[0])

            def err(phi: float, truth: float = truth) -> float:
                return abs((math.degrees(phi - truth) + 180.0) % 360.0 - 180.0)

            sym = face.symmetry
            row: dict[str, Any] = {"subject": subject.name, "sensor": sensor, "placement": pl.index}
            row["chosen"] = err(sym.phi)
            # where the chosen plane crosses the true one, behind the tip along the chosen direction
            d = np.array([math.cos(sym.phi), math.sin(sym.phi), 0.0])
            e_true = np.array([-math.sin(truth), math.cos(truth), 0.0])
            den = float(d @ e_true)
            row["crossing_m"] = float((sym.nose_tip - nose) @ e_true) / den if abs(den) > 1e-9 else math.nan
            for name, kw in VARIANTS.items():
                turned = refine_symmetry_plane(fp, sym.nose_tip, sym.phi, viewpoint=pc.viewpoint, **kw)
                row[name] = err(turned.phi)
            rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    from joblib import Parallel, delayed

    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit.cache import default_cache_dir
    from knitcap.studies.head_fit.study import PopulationSettings, specs_of

    s = PopulationSettings(
        population="tuning", mannequins=20, scans=10, placements=4, away=1,
        scan_path=str(default_scan_path()), cache_dir=str(default_cache_dir()),
    )  # fmt: skip
    tasks = [(spec, i, s) for i, spec in enumerate(specs_of(s))]
    rows = [r for part in Parallel(n_jobs=a.workers)(delayed(_head)(t) for t in tasks) for r in part]
    if a.out is not None:
        with a.out.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    off = np.array([r["crossing_m"] for r in rows if r["chosen"] > 2.0])
    off = off[np.isfinite(off)]
    q = np.quantile(off, [0.1, 0.5, 0.9]) if len(off) else [math.nan] * 3
    print(f"{len(rows)} face frames; the chosen plane more than 2 degrees off on {len(off)}, crossing")
    print(
        f"the true one {100 * q[1]:.1f} cm behind the tip (median; 10th-90th percentile "
        f"{100 * q[0]:.1f}-{100 * q[2]:.1f} cm)"
    )
    print("| plane | sensor | median | p90 | max | > 3 deg | > 5 deg |")
    print("|---|---|---|---|---|---|---|")
    for name in ["chosen", *VARIANTS]:
        for sensor in ("kinect1", "kinect2", "d435"):
            x = np.array([r[name] for r in rows if r["sensor"] == sensor])
            if not len(x):
                continue
            print(
                f"| {name} | {sensor} | {np.median(x):.2f} | {np.quantile(x, 0.9):.2f} | {x.max():.1f} | "
                f"{int(np.sum(x > 3))} | {int(np.sum(x > 5))} |"
            )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
