"""``knitcap study hyperparams`` (the paper's Fig. 8, §VII-B) and ``knitcap study toy-surrogates``
(the surrogates and the tube calibration on the toy world, docs/toy-world.md).

Every study writes into ``--out``, by default ``out/<study name>`` (never into the committed
docs/ unless asked).

Commands of this group register on :data:`knitcap.cli.app.study_app` when imported; heavy imports
live inside the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from knitcap.cli.app import study_app
from knitcap.errors import KnitcapError
from knitcap.fileio import Format, output_dir, output_target


@study_app.command("hyperparams")
def hyperparams_cmd(
    out: Path = typer.Option(
        Path("out/hyperparams"), "--out", help="Directory for the CSVs, figures and the table."
    ),
    panel: str = typer.Option("all", "--panel", help="a | b | c | d | e | f | all."),
    sessions: int = typer.Option(1000, "--sessions", help="Learning sessions per setting."),
    max_rollouts: int = typer.Option(300, "--max-rollouts", help="Budget of real rollouts per session."),
    engine: str = typer.Option("batched", "--engine", help="batched (NumPy, all sessions at once) | pycma."),
    seed: int | None = typer.Option(
        None,
        "--seed",
        help="Study seed (each session's seed is derived from it). Default: drawn and printed.",
    ),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes (default: CPUs)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Run on a Dask distributed cluster at tcp://HOST:PORT instead."
    ),
) -> None:
    """Fig. 8: solved sessions against rollouts for six hyperparameter variations on the toy world."""
    from knitcap import seeds
    from knitcap.studies.hyperparams import (
        check_options,
        markdown_table,
        parse_panels,
        run_study,
        write_outputs,
    )

    panels = parse_panels(panel)
    out = output_dir(out)
    check_options(
        panels,
        sessions=sessions,
        max_rollouts=max_rollouts,
        engine=engine,
        seed=0 if seed is None else seed,
        workers=workers,
        scheduler=scheduler,
    )
    seed = seeds.resolve(seed)
    res = run_study(
        panels,
        sessions=sessions,
        max_rollouts=max_rollouts,
        engine=engine,
        seed=seed,
        workers=workers,
        scheduler=scheduler,
        progress=True,
    )
    paths = write_outputs(res, out)
    typer.echo(markdown_table(res), nl=False)
    typer.echo(f"wall time {res.wall_s:.1f} s ({res.workers} worker(s)); wrote {len(paths)} files to {out}")


@study_app.command("toy-surrogates")
def toy_surrogates_cmd(
    out: Path = typer.Option(
        Path("out/toy-surrogates/toy-surrogates"),
        "--out",
        help="Output stem: writes STEM.csv (one row a session) and STEM.json (the summaries).",
    ),
    sessions: int = typer.Option(1000, "--sessions", help="Sessions per setting."),
    seed0: int | None = typer.Option(
        None, "--seed0", help="First session seed (seeds seed0 .. seed0 + sessions - 1). Default: drawn."
    ),
    surrogates: str = typer.Option(
        "none,preselect,replace,lq", "--surrogates", help="Comma-separated surrogates (see knitcap learn)."
    ),
    n_controls: int = typer.Option(6, "--n-controls", "-N", help="N, the number of control points."),
    half_width: str | None = typer.Option(
        None, "--half-width", help="Comma-separated tube half-widths (rad); default the toy's."
    ),
    sigma_delay: float | None = typer.Option(
        None, "--sigma-delay", help="The toy's delay (rad); default its own."
    ),
) -> None:
    """The toy world's learner comparison and tube calibration (docs/toy-world.md)."""
    from knitcap.checks import check_float, check_int, check_seed
    from knitcap.cli.options import parse_floats
    from knitcap.learn.config import SURROGATES
    from knitcap.studies.toy_surrogates import markdown_table, run_study, write_study

    check_int("--sessions", sessions, 1, 1_000_000)
    from knitcap import seeds

    if seed0 is not None:
        check_seed("--seed0", seed0)
    names = [x.strip() for x in surrogates.split(",") if x.strip()]
    bad = [x for x in names if x not in SURROGATES]
    if not names or bad:
        raise KnitcapError(f"--surrogates must be names among {', '.join(SURROGATES)}, got {surrogates!r}")
    widths = None if half_width is None else parse_floats(half_width, "--half-width")
    for w in widths or []:
        check_float("--half-width", w, 0.0, 1.0, low_open=True)
    if sigma_delay is not None:
        check_float("--sigma-delay", sigma_delay, 0.0, 3.2)
    n = check_int("--n-controls", n_controls, 4, 20)
    stem = output_dir(out.parent, option="--out") / out.name
    for suffix in (".csv", ".json"):
        output_target(
            stem.with_suffix(suffix), formats=(Format("csv", (".csv",)), Format("json", (".json",)))
        )
    rows, summaries, geometry = run_study(
        sessions=sessions,
        seed0=seeds.resolve(seed0, "--seed0"),
        surrogates=names,
        n_controls=n,
        half_widths=widths,
        sigma_delay=sigma_delay,
    )
    write_study(rows, summaries, geometry, out)
    typer.echo(markdown_table(summaries))
    typer.echo(f"wrote {out.with_suffix('.csv')} and {out.with_suffix('.json')}")
