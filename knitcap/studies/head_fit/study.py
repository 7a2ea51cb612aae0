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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS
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
    generations: int = GENERATIONS
    #: CMA-ES goes on after ``generations`` until converged, up to this many (None: exactly
    #: ``generations``; :func:`knitcap.head.refine.refine_ellipsoid`).
    max_generations: int | None = MAX_GENERATIONS
    frames: int = 1
    workers: int = 2
    scan_path: str | None = None
    cache_dir: str | None = None
    fit_options: dict[str, Any] = field(default_factory=dict)
    #: Each placement seen from its own camera (:mod:`.population`); off: the paper's camera.
    camera_spread: bool = False


def specs_of(s: PopulationSettings) -> list[MannequinSpec | ScanSpec]:
    """The heads of a run (no scan heads without the scan)."""
    out: list[MannequinSpec | ScanSpec] = list(mannequin_specs(s.mannequins, s.seed, s.population))
    if s.scan_path is not None:
        out += scan_specs(s.scans, s.seed, s.population)
    return out


def _head_task(task: tuple[MannequinSpec | ScanSpec, int, PopulationSettings, str]) -> dict[str, Any]:
    """One head: its mesh and truth, then every placement rendered by every sensor and fitted
    (``mode`` "fit") or its face candidates labelled ("calibrate")."""
    from knitcap.studies.head_fit.cache import StudyCache
    from knitcap.studies.head_fit.trials import face_candidate_rows, run_population_trial

    spec, index, s, mode = task
    c0 = time.process_time()
    cache = StudyCache(s.cache_dir)
    subject = build_subject(spec, s.scan_path, seed=index, cache=cache)
    rows: list[dict[str, Any]] = []
    for pl in placements(index, s.placements, s.away, s.seed, s.population, s.camera_spread):
        for sensor in s.sensors:
            if mode == "calibrate":
                rows += face_candidate_rows(subject, pl, sensor, cache=cache)
            else:
                rows.append(
                    run_population_trial(
                        subject,
                        pl,
                        sensor,
                        frames=s.frames,
                        generations=s.generations,
                        max_generations=s.max_generations,
                        fit_options=s.fit_options,
                        cache=cache,
                    )
                )
    return {
        "subject": subject.describe(),
        "rows": rows,
        "cpu_s": time.process_time() - c0,
        "cache": {"hits": cache.hits, "misses": cache.misses},
    }


def run_population(
    settings: PopulationSettings, *, mode: str = "fit", progress: bool = False
) -> dict[str, Any]:
    """Run every head of ``settings`` (``mode`` "fit": trials; "calibrate": face-candidate rows) on
    ``settings.workers`` local processes (:func:`knitcap.studies.runner.run_tasks`), with a
    progress bar when ``progress``."""
    from knitcap.studies.runner import run_tasks

    if settings.population not in ("tuning", "report"):
        raise KnitcapError(f"population must be tuning or report, got {settings.population!r}")
    specs = specs_of(settings)
    if not specs:
        raise KnitcapError("the population has no heads (give --mannequins or --scans > 0)")
    t0, c0 = time.perf_counter(), time.process_time()
    results: dict[str, dict[str, Any]] = {}
    tasks = [(spec, i, settings, mode) for i, spec in enumerate(specs)]
    run_tasks(
        _head_task,
        tasks,
        lambda task, res: results.__setitem__(task[0].name, res),
        workers=settings.workers,
        progress="head-fit heads" if progress else None,
    )
    ordered = [results[spec.name] for spec in specs]
    return {
        "settings": asdict(settings),
        "subjects": [r["subject"] for r in ordered],
        "rows": [row for r in ordered for row in r["rows"]],
        "wall_s": time.perf_counter() - t0,
        "cpu_s": sum(r["cpu_s"] for r in ordered) + (time.process_time() - c0),
        "cache": {
            "dir": settings.cache_dir,
            "hits": sum(r["cache"]["hits"] for r in ordered),
            "misses": sum(r["cache"]["misses"] for r in ordered),
        },
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "load_average": list(os.getloadavg()),
        },
        "command": "knitcap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else "",
    }


#: The seeds of the random head splits :func:`write_calibration` cross-validates the face model on
#: (``calibrate.cross_validate(seed=)``), besides the split by sorted name.
CV_SPLIT_SEEDS = tuple(range(5))


def write_calibration(result: dict[str, Any], out: Path, install: bool = False) -> Path:
    """Fit the face model on calibration rows and write it (and, with ``install``, into the package)."""
    from knitcap.fileio import write_bytes_atomic, write_json_atomic
    from knitcap.head.face import MODEL_PATH
    from knitcap.studies.head_fit.calibrate import cross_validate, fit_face_model

    meta = {
        "population": result["settings"]["population"],
        "seed": result["settings"]["seed"],
        "heads": len(result["subjects"]),
        "sensors": list(result["settings"]["sensors"]),
        "command": result["command"],
        "wall_s": result["wall_s"],
    }
    folds = 2
    cv = (
        cross_validate(result["rows"], folds=folds)
        if len({r["subject"] for r in result["rows"]}) >= folds
        else None
    )
    meta["cross_validated"] = None if cv is None else {"folds": folds, "by": "head", **cv}
    # The split by sorted name above is one of many, and the counts swing with the split (the
    # threshold sits near the highest-scoring turned-away heads): on the tuning population it
    # refused 44 faces where ten random splits refused 44-64, mean 56.7. So random splits are
    # recorded as well, each key a list over CV_SPLIT_SEEDS.
    meta["cross_validated_splits"] = None
    if cv is not None:
        splits = [cross_validate(result["rows"], folds=folds, seed=s) for s in CV_SPLIT_SEEDS]
        meta["cross_validated_splits"] = {
            "folds": folds,
            "by": "head",
            "seeds": list(CV_SPLIT_SEEDS),
            **{key: [cv_s[key] for cv_s in splits] for key in cv},
        }
    model = fit_face_model(result["rows"], meta=meta)
    path = out / "face_model.json"
    write_json_atomic(model.to_dict(), path)
    from knitcap.studies.head_fit.report import _csv

    write_bytes_atomic(_csv(result["rows"]), out / "face-candidates.csv")
    if install:
        write_json_atomic(model.to_dict(), MODEL_PATH)
    return path
