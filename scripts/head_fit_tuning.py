"""The head fit's tuning population with chosen ``fit_head`` options, and the paired comparison of
two population runs: how the settings of docs/results/head-fit-population.md were chosen.

    .venv/bin/python scripts/head_fit_tuning.py run OUT.json [--fit JSON] [--workers 2] [--camera-spread] \
        [--generations G] [--max-generations M | --fixed]
    .venv/bin/python scripts/head_fit_tuning.py summary RUN.json [RUN.json ...]
    .venv/bin/python scripts/head_fit_tuning.py paired BEFORE AFTER

``run``: the tuning population (20 procedural heads, 10 scan deformations, 4 face placements and 1
turned away each, 3 sensors; never the reported population) fitted with ``--fit`` (``fit_head``
keyword arguments, e.g. '{"footprint": false}' or '{"max_incidence_deg": 80}'), saved as JSON;
``--camera-spread``: each placement seen from its own camera (``knitcap study head-fit
--camera-spread``); ``--generations`` / ``--max-generations``: the refinement's budget (the
defaults of ``fit_head``; ``--fixed``: exactly ``--generations``, the budget before CMA-ES went on
until converged).
``summary``: per sensor, the median, p90 and worst ratio, the medians of b - best b and a - best
a (mm), faces with the nose more than 10 mm off, faces refused, turned-away heads accepted, and
the median and largest size of the tilt's error (runs that recorded it).
``paired``: two runs (their JSON, or the ``population-trials.csv`` of ``knitcap study head-fit
--population``) compared trial by trial: the median change of the ratio with a 95 % bootstrap
interval (2,000 resamples, seed 0), the mean, the share of trials better, per kind of head.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

SENSORS = ("kinect1", "kinect2", "d435")


def run(
    out: Path,
    fit: dict[str, Any],
    workers: int,
    camera_spread: bool = False,
    generations: int | None = None,
    max_generations: int | str | None = "default",
) -> None:
    from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS
    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit.study import PopulationSettings, run_population

    g = GENERATIONS if generations is None else generations
    most = max(MAX_GENERATIONS, g) if max_generations == "default" else max_generations

    settings = PopulationSettings(
        population="tuning", mannequins=20, scans=10, placements=4, away=1, workers=workers,
        scan_path=str(default_scan_path()), fit_options=fit, camera_spread=camera_spread,
        generations=g, max_generations=most,
    )  # fmt: skip
    result = run_population(settings, progress=True)
    out.write_text(json.dumps(result, default=str))
    summary([out])


def summary(paths: list[Path]) -> None:
    for path in paths:
        r = json.loads(path.read_text())
        best = {d["name"]: d for d in r["subjects"]}
        print(f"== {path}  wall {r['wall_s']:.0f} s  fit options {r['settings']['fit_options']}")
        for sensor in r["settings"]["sensors"]:
            rows = [x for x in r["rows"] if x["sensor"] == sensor and not x["away"]]
            ok = [x for x in rows if not x["refused"]]
            ratio = np.array([x["ratio"] for x in ok])
            db = np.median([x["b_mm"] - best[x["subject"]]["best_b_mm"] for x in ok])
            da = np.median([x["a_mm"] - best[x["subject"]]["best_a_mm"] for x in ok])
            nose = sum(x["nose_error_mm"] > 10 for x in ok)
            away = [x for x in r["rows"] if x["sensor"] == sensor and x["away"]]
            tilt = np.abs([x["tilt_error_deg"] for x in ok if "tilt_error_deg" in x])
            tilt_txt = f" tilt |median| {np.median(tilt):.1f} max {tilt.max():.1f} deg" if len(tilt) else ""
            print(
                f"{sensor:8s} median {np.median(ratio):.3f} p90 {np.quantile(ratio, 0.9):.3f} "
                f"worst {ratio.max():.2f} b-best {db:+.2f} a-best {da:+.2f} mm nose>10 {nose} "
                f"refused {len(rows) - len(ok)}/{len(rows)} away accepted "
                f"{sum(not x['refused'] for x in away)}/{len(away)}{tilt_txt}"
            )


def _trials(path: Path) -> dict[tuple[str, str, str], dict[str, Any]]:
    if path.suffix == ".csv":
        rows: list[dict[str, Any]] = list(csv.DictReader(path.open()))
        keep = [r for r in rows if r["away"] == "False" and r["refused"] == "False"]
    else:
        keep = [r for r in json.loads(path.read_text())["rows"] if not r["away"] and not r["refused"]]
    return {(r["subject"], r["sensor"], str(r["placement"])): r for r in keep}


def paired(before: Path, after: Path) -> None:
    a, b = _trials(before), _trials(after)
    for sensor in SENSORS:
        keys = [k for k in a if k in b and k[1] == sensor]
        if not keys:
            continue
        d = np.array([float(b[k]["ratio"]) - float(a[k]["ratio"]) for k in keys])
        boot = np.median(d[np.random.default_rng(0).integers(0, len(d), (2000, len(d)))], axis=1)
        kinds: dict[str, list[float]] = {}
        for k, v in zip(keys, d, strict=True):
            kinds.setdefault(str(a[k]["kind"]), []).append(float(v))
        per_kind = " ".join(f"{kind} {np.median(v):+.3f}" for kind, v in kinds.items())
        print(
            f"{sensor:8s} trials {len(d)} median {np.median(d):+.4f} "
            f"[{np.quantile(boot, 0.025):+.4f}, {np.quantile(boot, 0.975):+.4f}] mean {d.mean():+.4f} "
            f"better {np.mean(d < 0):.0%} | {per_kind}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--fit", default="{}", help="fit_head keyword arguments (JSON)")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--camera-spread", action="store_true", help="each placement its own camera")
    r.add_argument("--generations", type=int, default=None, help="CMA-ES generations, at least")
    budget = r.add_mutually_exclusive_group()
    budget.add_argument("--max-generations", type=int, default=None, help="then on until converged, up to")
    budget.add_argument("--fixed", action="store_true", help="exactly --generations")
    s = sub.add_parser("summary")
    s.add_argument("runs", type=Path, nargs="+")
    p = sub.add_parser("paired")
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        try:
            fit = json.loads(args.fit)
        except json.JSONDecodeError as exc:
            ap.error(f"--fit is not JSON: {exc}")
        if not isinstance(fit, dict):
            ap.error("--fit must be a JSON object of fit_head keyword arguments")
        if args.generations is not None and args.generations < 1:
            ap.error("--generations must be at least 1")
        if args.max_generations is not None and args.max_generations < (args.generations or 1):
            ap.error("--max-generations must be at least --generations")
        most = None if args.fixed else ("default" if args.max_generations is None else args.max_generations)
        run(args.out, fit, args.workers, args.camera_spread, args.generations, most)
    elif args.cmd == "summary":
        summary(args.runs)
    else:
        paired(args.before, args.after)
    return 0


if __name__ == "__main__":
    sys.exit(main())
