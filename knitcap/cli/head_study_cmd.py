"""``knitcap study head-fit``: the paper's §VII-A experiment, and with ``--population`` the labelled
population study of issue 14 (``--calibrate``: fit the face model on the tuning population).
Results go to ``--out`` (default: a folder under out/), never into the committed docs/ unless asked."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from knitcap.cli.app import study_app
from knitcap.cli.head_options import (
    check_budget,
    generations_option,
    max_generations_option,
    no_triaxial_option,
    outline_weight_option,
    rim_incidence_option,
)
from knitcap.errors import KnitcapError
from knitcap.head.fit_defaults import MAX_POINTS


def _warn(message: str) -> None:
    print(f"knitcap: warning: {message}", file=sys.stderr)


@study_app.command("head-fit")
def study_head_fit_cmd(
    out: Path | None = typer.Option(
        None,
        "--out",
        help="Folder for the tables, CSV, JSON and figures (default: out/head-fit[-population]).",
    ),
    population: bool = typer.Option(False, "--population", help="The population study (issue 14)."),
    calibrate: bool = typer.Option(False, "--calibrate", help="Fit the face model on the tuning population."),
    install: bool = typer.Option(
        False, "--install", help="With --calibrate: also replace the packaged face model."
    ),
    which: str = typer.Option("report", "--which", help="With --population: report | tuning population."),
    mannequins: int = typer.Option(30, "--mannequins", help="Procedural heads (population)."),
    scans: int = typer.Option(14, "--scans", help="Deformations of the scan (population)."),
    placements: int = typer.Option(10, "--placements", help="Face placements per head (population)."),
    away: int = typer.Option(2, "--away", help="Turned-away placements per head (population)."),
    sensors: str = typer.Option("kinect1,kinect2,d435", "--sensors", help="Sensors, comma-separated."),
    frames: int = typer.Option(1, "--frames", help="Frames fused per fit (population; 1 = single frame)."),
    workers: int = typer.Option(2, "--workers", help="Local worker processes (population)."),
    trials: int = typer.Option(10, "--trials", help="Placements per head (paper experiment: 10)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the placements, the noise and CMA-ES."),
    generations: int = generations_option(),
    max_generations: int | None = max_generations_option(),
    scan: Path | None = typer.Option(
        None, "--scan", help="The real scan (default: ../shared/data/heads/...)."
    ),
    no_scan: bool = typer.Option(False, "--no-scan", help="Without the scan (procedural heads only)."),
    max_points: int = typer.Option(MAX_POINTS, "--max-points", help="Upper-head points CMA-ES evaluates."),
    back: str = typer.Option(
        "outline",
        "--back",
        help="The unseen back: outline (default) | silhouette | no-return | prior | both | paper.",
    ),
    outline_weight: float | None = outline_weight_option(),
    no_triaxial: bool = no_triaxial_option(),
    rim_incidence: float | None = rim_incidence_option(),
    no_mirror: bool = typer.Option(
        False,
        "--no-mirror",
        help="Population: keep each face's symmetry plane as the paper's measure chose it.",
    ),
    refuse_hidden_nose: bool = typer.Option(
        False,
        "--refuse-hidden-nose",
        help="Population: refuse a face whose nose may be in a hole of the data (fit-head's option).",
    ),
    camera_spread: bool = typer.Option(
        False,
        "--camera-spread",
        help="Population: each placement seen from its own camera, 0.7-1.3 m away and 30-60 degrees "
        "above (default: the paper's camera, 0.9 m and 45 degrees).",
    ),
    cache: Path | None = typer.Option(
        None,
        "--cache",
        help="Population: folder of cached heads and frames (default: $XDG_CACHE_HOME/knitcap/head-fit).",
    ),
    no_cache: bool = typer.Option(
        False, "--no-cache", help="Population: compute every head and frame afresh."
    ),
) -> None:
    """The head-fit experiments: paper §VII-A (10 placements of the mannequin and the scan), or the
    labelled population of heads, placements and sensors with the targets of issue 14."""
    from knitcap.checks import check_choice, check_int, check_seed
    from knitcap.head.prior import back_options
    from knitcap.head.sensors import get_sensor
    from knitcap.studies.head_fit import default_scan_path

    seed = check_seed("--seed", seed)
    generations, max_generations = check_budget(generations, max_generations)
    max_points = check_int("--max-points", max_points, 50, 1_000_000)
    # every number is checked whatever the mode, so that a typo never starts a long run
    mannequins = check_int("--mannequins", mannequins, 0, 1000)
    scans = check_int("--scans", scans, 0, 1000)
    placements = check_int("--placements", placements, 0, 100)
    away = check_int("--away", away, 0, 100)
    frames = check_int("--frames", frames, 1, 30)
    workers = check_int("--workers", workers, 1, 64)
    trials = check_int("--trials", trials, 2, 1000)
    back_opts = back_options(back, outline_weight, triaxial=not no_triaxial, rim_incidence=rim_incidence)
    which = check_choice("--which", which, ("report", "tuning"))
    scan_path = None if no_scan else (scan if scan is not None else default_scan_path())
    if scan is not None and not scan.exists():
        raise KnitcapError(f"scan not found: {scan}")
    if scan_path is not None and not Path(scan_path).exists():
        _warn(f"the real scan is not at {scan_path}; the study runs on procedural heads only")
        scan_path = None
    names = tuple(x for x in sensors.replace(" ", "").split(",") if x)
    for x in names:
        get_sensor(x)
    if not names or len(set(names)) != len(names):
        raise KnitcapError(
            f"--sensors must name each of kinect1, kinect2, d435 at most once, got {sensors!r}"
        )
    if population and calibrate:
        raise KnitcapError("give --population or --calibrate, not both")
    if camera_spread and not (population or calibrate):
        raise KnitcapError(
            "--camera-spread is only used with --population or --calibrate (the paper's experiment "
            "keeps the paper's camera)"
        )
    if not (population or calibrate):
        from knitcap.studies.head_fit import run_head_fit_study

        result = run_head_fit_study(
            out or Path("out/head-fit"),
            trials=trials,
            seed=seed,
            generations=generations,
            max_generations=max_generations,
            scan_path=scan_path,
            max_points=max_points,
            progress=True,
        )
        print(result.markdown_table())
        for f in result.files:
            print(f"wrote {f}")
        return
    from knitcap.studies.head_fit.cache import default_cache_dir
    from knitcap.studies.head_fit.study import PopulationSettings, run_population, write_calibration

    names = tuple(s for s in sensors.replace(" ", "").split(",") if s)
    for s in names:
        get_sensor(s)
    if not names or len(set(names)) != len(names):
        raise KnitcapError(
            f"--sensors must name each of kinect1, kinect2, d435 at most once, got {sensors!r}"
        )
    settings = PopulationSettings(
        population="tuning" if calibrate else which,
        seed=seed,
        mannequins=mannequins,
        scans=scans,
        placements=placements,
        away=away,
        sensors=names,
        generations=generations,
        max_generations=max_generations,
        frames=frames,
        workers=workers,
        scan_path=None if scan_path is None else str(scan_path),
        cache_dir=None if no_cache else str(cache or default_cache_dir()),
        camera_spread=camera_spread,
        fit_options={
            "max_points": max_points,
            **back_opts,
            "mirror": not no_mirror,
            **({"refuse_hidden_nose": True} if refuse_hidden_nose else {}),
        },
    )
    if settings.placements + settings.away == 0:
        raise KnitcapError("--placements and --away are both 0: there is nothing to fit")
    folder = out or Path("out/head-fit-calibration" if calibrate else "out/head-fit-population")
    result = run_population(settings, mode="calibrate" if calibrate else "fit", progress=True)
    if calibrate:
        path = write_calibration(result, folder, install=install)
        print(f"wrote {path}" + (" (and installed it as the packaged face model)" if install else ""))
        return
    from knitcap.studies.head_fit.report import write_population_report

    files, text = write_population_report(result, folder)
    print(text)
    for f in files:
        print(f"wrote {f}")
