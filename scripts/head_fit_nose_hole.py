"""Noses in a hole of the data: the measurement behind the constants of knitcap/head/nose_hole.py
(docs/results/head-fit-population.md, "Noses in a hole").

``run OUT.json --seed S``: the tuning population of seed S (20 procedural heads and 10 scan
deformations, 4 face placements each, the three sensors; the installed face model was fitted on
seed 0), every frame with, besides its own holes, a hole of 4-12 px radius centred within half its
radius of the true nose's pixel (probability 0.3, ``mode`` 1) or one 20-45 mm from the true nose
that does not cover its pixel (probability 0.3, ``mode`` 2), or none (``mode`` 0), all seeded.
Each frame is fitted with the check recorded but not refusing (the default), and the
check is run again on the fit's own inputs with other settings (``VARIANTS``).

``table OUT.json ...``: per setting and threshold, the fits that are wrong (nose > 10 mm or
heading > 5 deg) that the check would refuse, and the right ones it would refuse, by mode.

    .venv/bin/python scripts/head_fit_nose_hole.py run /tmp/nh1.json --seed 1
    .venv/bin/python scripts/head_fit_nose_hole.py table /tmp/nh1.json /tmp/nh2.json /tmp/nh3.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

#: (ring_quantile, protrusion m, slab m) of the variants recomputed on each fit's inputs.
VARIANTS = list(itertools.product((0.5, 1.0), (0.025, 0.030, 0.035), (0.004, 0.006, 0.010)))
THRESHOLDS_MM = (10.0, 12.0, 15.0, 20.0, 25.0)
MODES = ("own holes only", "a hole over the nose", "a hole 20-45 mm from the nose")


def _settings(seed: int) -> Any:
    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit.study import PopulationSettings

    return PopulationSettings(
        population="tuning", mannequins=20, scans=10, placements=4, away=0, seed=seed,
        scan_path=str(default_scan_path()),
    )  # fmt: skip


def _head(task: tuple[int, int]) -> list[dict[str, Any]]:
    import knitcap.head.pipeline as pipeline
    from knitcap.errors import KnitcapError
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.nose_hole import nose_hole
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.study import specs_of
    from knitcap.studies.head_fit.subjects import build_subject, drop_disc, heading_error_deg
    from knitcap.studies.head_fit.trials import _truth_in_world, nose_readings, render

    index, seed = task
    s = _settings(seed)
    subject = build_subject(specs_of(s)[index], s.scan_path, seed=index)
    seen: dict[str, Any] = {}

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen["args"], seen["kwargs"] = args, kwargs
        return nose_hole(*args, **kwargs)

    pipeline.nose_hole = spy  # the check's own inputs, to run it again with other settings
    rows = []
    for pl in placements(index, s.placements, s.away, s.seed, s.population):
        for k, sensor in enumerate(s.sensors):
            frame, pts = render(subject, pl, sensor)
            _, nose_true, v_true = _truth_in_world(subject, frame.mesh2world)
            rng = np.random.default_rng([seed, 77, index, pl.index, k])
            mode = int(rng.choice(3, p=[0.4, 0.3, 0.3]))
            cloud = pts[0]
            dist = np.linalg.norm(np.nan_to_num(frame.points, nan=9.0) - nose_true, axis=-1)
            nr, nc = np.unravel_index(np.argmin(dist), dist.shape)
            if mode == 1:
                rad, off, ang = rng.uniform(4, 12), rng.uniform(0, 0.5), rng.uniform(0, 2 * math.pi)
                cloud = drop_disc(cloud, nr + off * rad * math.sin(ang), nc + off * rad * math.cos(ang), rad)
            elif mode == 2:
                near = np.argwhere((dist > 0.02) & (dist < 0.045))
                for _ in range(100):
                    r0, c0 = near[rng.integers(len(near))]
                    rad = rng.uniform(4, 12)
                    if math.hypot(r0 - nr, c0 - nc) > rad + 2:
                        break
                cloud = drop_disc(cloud, r0, c0, rad)
            rec: dict[str, Any] = {
                "subject": subject.name, "kind": subject.spec.kind, "sensor": sensor,
                "placement": pl.index, "yaw_deg": pl.yaw_deg, "mode": mode,
                "nose_readings": nose_readings(cloud, nose_true),
            }  # fmt: skip
            seen.clear()
            try:
                pc = cloud_from_points(cloud, viewpoint=frame.viewpoint, source=subject.name)
                head = pipeline.fit_head(pc, seed=pl.seed % 2**31 + 1)
            except KnitcapError as exc:
                rec.update(refused=True, reason=str(exc))
                rows.append(rec)
                continue
            variants = []
            for q, prot, slab in VARIANTS:
                kw = {**seen["kwargs"], "rng": np.random.default_rng([pl.seed % 2**31 + 1, 4])}
                r = nose_hole(*seen["args"], **kw, ring_quantile=q, protrusion=prot, slab=slab)
                variants.append(None if not math.isfinite(r.hidden_ahead) else 1000 * r.hidden_ahead)
            rec.update(
                refused=False, reason="", confidence=head.extra["face"]["confidence"],
                nose_error_mm=1000 * float(np.linalg.norm(head.nose_tip - nose_true)),
                heading_error_deg=heading_error_deg(head.ellipsoid.v, v_true),
                nose_hole=head.extra["face"]["nose_hole"], variants=variants,
            )  # fmt: skip
            rows.append(rec)
    return rows


def run(out: Path, seed: int, workers: int) -> None:
    from knitcap.studies.head_fit.study import specs_of

    n = len(specs_of(_settings(seed)))
    rows: list[dict[str, Any]] = []
    with Pool(workers) as pool:
        for k, part in enumerate(pool.imap_unordered(_head, [(i, seed) for i in range(n)]), start=1):
            rows += part
            print(f"{k}/{n} heads, {len(rows)} frames", flush=True)
    out.write_text(json.dumps({"seed": seed, "variants": VARIANTS, "rows": rows}))
    print(f"wrote {out}")


def table(paths: list[Path]) -> None:
    rows: list[dict[str, Any]] = []
    for path in paths:
        rows += json.loads(path.read_text())["rows"]
    fitted = [r for r in rows if not r["refused"]]
    bad = np.array([r["nose_error_mm"] > 10 or r["heading_error_deg"] > 5 for r in fitted])
    mode = np.array([r["mode"] for r in fitted])
    unseen = np.array([r["nose_readings"] == 0 for r in fitted])
    print(f"{len(rows)} frames, {len(rows) - len(fitted)} refused by the face finder, {len(fitted)} fitted:")
    for k, name in enumerate(MODES):
        sel = mode == k
        counts = f"{sel.sum()} fitted, {bad[sel].sum()} wrong, {unseen[sel].sum()} unseen noses"
        print(f"  mode {k} ({name}): {counts}")
    print()
    print(
        "ring quantile | protrusion mm | slab mm | refuse at mm | wrong refused | right refused (modes 0/1/2)"
    )
    for v, (q, prot, slab) in enumerate(VARIANTS):
        ahead = np.array([np.nan if r["variants"][v] is None else r["variants"][v] for r in fitted])
        for t in THRESHOLDS_MM:
            hit = np.nan_to_num(ahead, nan=-1.0) >= t
            by_mode = "/".join(str(int((hit & ~bad & (mode == k)).sum())) for k in range(3))
            setting = f"{q:g} | {1000 * prot:g} | {1000 * slab:g} | {t:g}"
            wrong = f"{int((hit & bad).sum())} of {int(bad.sum())}"
            right = f"{int((hit & ~bad).sum())} of {int((~bad).sum())} ({by_mode})"
            print(f"{setting} | {wrong} | {right}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--seed", type=int, required=True)
    r.add_argument("--workers", type=int, default=2)
    t = sub.add_parser("table")
    t.add_argument("paths", type=Path, nargs="+")
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.out, a.seed, a.workers)
    else:
        table(a.paths)


if __name__ == "__main__":
    main()
