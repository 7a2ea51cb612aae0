"""How the nose's front rule of ``knitcap.head.face`` was chosen (docs/results/head-fit-population.md,
"The nose tip on a flat front"): on the tuning population only, the face found on every face
frame with the rule switched off (the parabola's vertex alone), its profile, and the true tip;
then each candidate rule for the tip's height evaluated on those frames, per sensor.

    .venv/bin/python scripts/head_fit_nose_front.py dump OUT.pkl [--workers 2]
    .venv/bin/python scripts/head_fit_nose_front.py rules OUT.pkl

``dump`` renders (or reads from the study's cache) the 20 procedural heads and 10 scan
deformations x 4 face placements x 3 sensors of the tuning population and runs ``fit_head`` up
to its face step. ``rules``: per sensor, the median, 90th percentile and largest nose error (mm),
the fits more than 10 and more than 7 mm off, and the median height error (mm, + too high), for
the vertex alone and for each rule: the front followed down from the vertex while the profile stays
within DROP of its highest value, the tip put at the front's last row ("end"), one row above it
("end-1"), or halfway from the vertex to either ("mid", "mid-1"; the kept rule is "mid-1" at 3 mm).
Only the tip's height changes between rules (its lateral and forward position are the vertex's).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np

SENSORS = ("kinect1", "kinect2", "d435")


def _settings() -> Any:
    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit.study import PopulationSettings

    return PopulationSettings(
        population="tuning", mannequins=20, scans=10, placements=4, away=1, scan_path=str(default_scan_path())
    )


def _frames_of(index: int) -> list[dict[str, Any]]:
    import knitcap.head.face as face
    from knitcap.errors import KnitcapError
    from knitcap.head import pipeline
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.studies.head_fit import trials
    from knitcap.studies.head_fit.cache import StudyCache
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.study import specs_of
    from knitcap.studies.head_fit.subjects import build_subject

    face.TIP_FRONT_DROP = -1.0  # the rule off: the front never goes on below the vertex
    s = _settings()
    spec = specs_of(s)[index]
    cache = StudyCache(None)
    subject = build_subject(spec, s.scan_path, seed=index, cache=cache)
    found: dict[str, Any] = {}

    def stop_after_face(points: Any, viewpoint: Any, **kw: Any) -> Any:
        found["face"] = face.find_face(points, viewpoint, **kw)
        raise KnitcapError("face found")

    pipeline.find_face = stop_after_face
    out = []
    for pl in placements(index, s.placements, s.away, s.seed, s.population):
        if pl.away:
            continue
        for sensor in SENSORS:
            f, pts = trials.render(subject, pl, sensor, 1, cache)
            _, nose_true, _ = trials._truth_in_world(subject, f.mesh2world)
            pc = cloud_from_points(pts[0], viewpoint=f.viewpoint)
            found.clear()
            try:
                pipeline.fit_head(pc, seed=1)
            except KnitcapError:
                pass
            row = {
                "subject": subject.name,
                "sensor": sensor,
                "placement": pl.index,
                "refused": "face" not in found,
            }
            if "face" in found:
                r = found["face"]
                c = r.candidates[r.chosen]
                img = c.axis.image
                row.update(
                    prof=face._profile(img, c.axis.q, face._smoothed(img.depth)),
                    z_top=img.z_top, cell=img.cell, nose=r.symmetry.nose_tip, true=pc.cloud2fit @ nose_true,
                )  # fmt: skip
            out.append(row)
    return out


def dump(path: Path, workers: int) -> None:
    from joblib import Parallel, delayed

    from knitcap.studies.head_fit.study import specs_of

    n = len(specs_of(_settings()))
    parts = Parallel(n_jobs=workers)(delayed(_frames_of)(i) for i in range(n))
    rows = [r for p in parts for r in p]
    path.write_bytes(pickle.dumps(rows))
    print(f"{len(rows)} face frames ({sum(r['refused'] for r in rows)} refused) -> {path}")


def rules(path: Path) -> None:
    from knitcap.head.face import _front_end as front_end

    rows = [r for r in pickle.loads(path.read_bytes()) if not r["refused"]]

    def height(r: dict[str, Any], drop: float | None, where: str) -> float:
        vertex = (r["z_top"] - r["nose"][2]) / r["cell"] - 0.5
        if drop is None:
            return float(r["nose"][2])
        end = front_end(r["prof"], round(vertex), drop)
        row = {"end": end, "end-1": end - 1.0, "mid": (vertex + end) / 2, "mid-1": (vertex + end - 1.0) / 2}[
            where
        ]
        return float(r["z_top"] - (max(vertex, row) + 0.5) * r["cell"])

    variants: list[tuple[str, float | None, str]] = [("vertex alone", None, "")]
    variants += [
        (f"{w} {d * 1000:.1f} mm", d, w)
        for w in ("end", "end-1", "mid", "mid-1")
        for d in (0.0015, 0.002, 0.0025, 0.003)
    ]
    for name, drop, where in variants:
        cells = []
        for sensor in SENSORS:
            err, up = [], []
            for r in (x for x in rows if x["sensor"] == sensor):
                nose = np.array(r["nose"], float)
                nose[2] = height(r, drop, where)
                e = (nose - r["true"]) * 1000
                err.append(float(np.linalg.norm(e)))
                up.append(float(e[2]))
            a = np.array(err)
            cells.append(
                f"{sensor} {np.median(a):.2f} / {np.quantile(a, 0.9):.2f} / {a.max():.1f} "
                f">10: {int(np.sum(a > 10))} >7: {int(np.sum(a > 7))} up {np.median(up):+.2f}"
            )
        print(f"{name:16s} | " + " | ".join(cells))


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out", type=Path)
    d.add_argument("--workers", type=int, default=2)
    r = sub.add_parser("rules")
    r.add_argument("dump", type=Path)
    a = ap.parse_args(argv)
    if a.cmd == "dump":
        dump(a.out, a.workers)
    else:
        rules(a.dump)


if __name__ == "__main__":
    main(sys.argv[1:])
