"""``knitcap study hyperparams``: the paper's hyperparameter study (§VII-B, Fig. 8) on the toy world.

Commands of this group register on :data:`knitcap.cli.app.study_app` when imported; heavy imports
live inside the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from knitcap.cli.app import study_app


@study_app.command("hyperparams")
def hyperparams_cmd(
    out: Path = typer.Option(..., "--out", help="Directory for the CSVs, figures and the table."),
    panel: str = typer.Option("all", "--panel", help="a | b | c | d | e | f | all."),
    sessions: int = typer.Option(1000, "--sessions", help="Learning sessions per setting."),
    max_rollouts: int = typer.Option(300, "--max-rollouts", help="Budget of real rollouts per session."),
    engine: str = typer.Option("batched", "--engine", help="batched (NumPy, all sessions at once) | pycma."),
    seed: int = typer.Option(0, "--seed", help="Study seed (each session's seed is derived from it)."),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes (default: CPUs)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Run on a Dask distributed cluster at tcp://HOST:PORT instead."
    ),
) -> None:
    """Fig. 8: solved sessions against rollouts for six hyperparameter variations on the toy world."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from knitcap.studies.hyperparams import (
        check_options,
        markdown_table,
        parse_panels,
        run_study,
        write_outputs,
    )

    panels = parse_panels(panel)
    check_options(
        panels,
        sessions=sessions,
        max_rollouts=max_rollouts,
        engine=engine,
        seed=seed,
        workers=workers,
        scheduler=scheduler,
    )
    console = Console(stderr=True)
    with Progress(
        TextColumn("fig8 sessions"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console
    ) as bar:
        job = bar.add_task("sessions", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(job, completed=done, total=total)

        res = run_study(
            panels,
            sessions=sessions,
            max_rollouts=max_rollouts,
            engine=engine,
            seed=seed,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
        )
    paths = write_outputs(res, out)
    typer.echo(markdown_table(res), nl=False)
    typer.echo(f"wall time {res.wall_s:.1f} s ({res.workers} worker(s)); wrote {len(paths)} files to {out}")
