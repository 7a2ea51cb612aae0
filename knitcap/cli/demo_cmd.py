"""``knitcap demo``: what ``make demo`` runs."""

from __future__ import annotations

from pathlib import Path

import typer

from knitcap.cli.app import app


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("out"), "--out", help="Folder for everything the demo writes."),
    seed: int = typer.Option(1, "--seed", help="Seed of every random choice of the demo."),
    workers: int = typer.Option(2, "--workers", help="Worker processes for the cloth rollouts."),
    eval_trials: int = typer.Option(60, "--eval-trials", help="Randomised trials of the learned policy."),
    uncover_trials: int = typer.Option(
        20, "--uncover-trials", help="Randomised trials of the eye uncovering."
    ),
    max_rollouts: int = typer.Option(
        72, "--max-rollouts", help="Budget of the learning session (the paper's robot: 72)."
    ),
) -> None:
    """Run the paper's whole pipeline on embedded defaults (mannequin, depth camera, head fit, policy
    space, learning in the cloth world, evaluation as rates over randomised trials, eye uncovering)
    and write the report into --out."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")

    from knitcap.checks import check_int, check_seed

    check_seed("--seed", seed)
    check_int("--workers", workers, 0, 512)
    check_int("--max-rollouts", max_rollouts, 1, 100_000)
    check_int("--eval-trials", eval_trials, 1, 100_000)
    check_int("--uncover-trials", uncover_trials, 1, 100_000)
    from knitcap.demo import run_demo

    result = run_demo(
        out,
        seed=seed,
        workers=workers,
        max_rollouts=max_rollouts,
        eval_trials=eval_trials,
        uncover_trials=uncover_trials,
        echo=typer.echo,
    )
    typer.echo(f"demo done in {result.numbers.get('demo_s', 0):.0f} s; the files are in {out}/")
    typer.echo(f"report: {result.report}")
