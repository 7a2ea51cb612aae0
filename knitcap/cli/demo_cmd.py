"""``knitcap demo``: what ``make demo`` runs."""

from __future__ import annotations

from pathlib import Path

import typer

from knitcap.cli.app import app


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("out"), "--out", help="Folder for everything the demo writes."),
) -> None:
    """Run the whole pipeline on embedded defaults and write its files into --out."""
    from knitcap.demo import run_demo

    result = run_demo(out, echo=typer.echo)
    for name, path in result.files.items():
        typer.echo(f"  {name}: {path}")
    typer.echo(f"demo done: everything is in {out}/")
