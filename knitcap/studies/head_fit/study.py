"""``knitcap study head-fit --population``: the labelled population study of issue 14, and
``--calibrate``: fitting the face model on the tuning population.

Each head is one task (its mesh and truth are built once, then every placement is rendered by every
sensor and fitted); tasks run in ``workers`` local processes (joblib), results are identical for any
number of workers (every draw comes from the head's and the placement's own seeds).
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.studies.head_fit.population import SENSORS, mannequin_specs, placements, scan_specs
from knitcap.studies.head_fit.subjects import MannequinSpec, ScanSpec, build_subject


@dataclass
class PopulationSettings:
    """What a population run covers."""

    population: str = "report"
    seed: int = 0
    mannequins: int = 30
    scans: int = 14
    placements: int = 10
    away: int = 2
    sensors: tuple[str, ...] = SENSORS
    generations: int = 30
    frames: int = 1
    workers: int = 2
    scan_path: str | None = None
    fit_options: dict[str, Any] = field(default_factory=dict)


def specs_of(s: PopulationSettings) -> list[MannequinSpec | ScanSpec]:
    """The heads of a run (no scan heads without the scan)."""
    out: list[MannequinSpec | ScanSpec] = list(mannequin_specs(s.mannequins, s.seed, s.population))
    if s.scan_path is not None:
        out += scan_specs(s.scans, s.seed, s.population)
    return out


def _head_task(
    spec: MannequinSpec | ScanSpec, index: int, s: PopulationSettings, mode: str
) -> dict[str, Any]:
    from knitcap.studies.head_fit.trials import face_candidate_rows, run_population_trial

    c0 = time.process_time()
    subject = build_subject(spec, s.scan_path, seed=index)
    rows: list[dict[str, Any]] = []
    for pl in placements(index, s.placements, s.away, s.seed, s.population):
        for sensor in s.sensors:
            if mode == "calibrate":
                rows += face_candidate_rows(subject, pl, sensor)
            else:
                rows.append(
                    run_population_trial(
                        subject,
                        pl,
                        sensor,
                        frames=s.frames,
                        generations=s.generations,
                        fit_options=s.fit_options,
                    )
                )
    return {"subject": subject.describe(), "rows": rows, "cpu_s": time.process_time() - c0}


def run_population(
    settings: PopulationSettings, *, mode: str = "fit", progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """Run every head of ``settings`` (``mode`` "fit": trials; "calibrate": face-candidate rows)."""
    from joblib import Parallel, delayed

    if settings.population not in ("tuning", "report"):
        raise KnitcapError(f"population must be tuning or report, got {settings.population!r}")
    specs = specs_of(settings)
    if not specs:
        raise KnitcapError("the population has no heads (give --mannequins or --scans > 0)")
    t0, c0 = time.perf_counter(), time.process_time()
    results = []
    jobs = (delayed(_head_task)(spec, i, settings, mode) for i, spec in enumerate(specs))
    par = Parallel(n_jobs=max(1, settings.workers), return_as="generator_unordered")
    for k, res in enumerate(par(jobs)):
        results.append(res)
        if progress is not None:
            progress(k + 1, len(specs))
    order = {spec.name: i for i, spec in enumerate(specs)}
    results.sort(key=lambda r: order[r["subject"]["name"]])
    return {
        "settings": asdict(settings),
        "subjects": [r["subject"] for r in results],
        "rows": [row for r in results for row in r["rows"]],
        "wall_s": time.perf_counter() - t0,
        "cpu_s": sum(r["cpu_s"] for r in results) + (time.process_time() - c0),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "load_average": list(os.getloadavg()),
        },
        "command": "knitcap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else "",
    }


def write_calibration(result: dict[str, Any], out: Path, install: bool = False) -> Path:
    """Fit the face model on calibration rows and write it (and, with ``install``, into the package)."""
    from knitcap.fileio import write_bytes_atomic, write_json_atomic
    from knitcap.head.face import MODEL_PATH
    from knitcap.studies.head_fit.calibrate import fit_face_model

    meta = {
        "population": result["settings"]["population"],
        "seed": result["settings"]["seed"],
        "heads": len(result["subjects"]),
        "sensors": list(result["settings"]["sensors"]),
        "command": result["command"],
        "wall_s": result["wall_s"],
    }
    model = fit_face_model(result["rows"], meta=meta)
    path = out / "face_model.json"
    write_json_atomic(model.to_dict(), path)
    from knitcap.studies.head_fit.report import _csv

    write_bytes_atomic(_csv(result["rows"]), out / "face-candidates.csv")
    if install:
        write_json_atomic(model.to_dict(), MODEL_PATH)
    return path
