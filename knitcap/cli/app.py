"""The typer application objects that the command modules register their commands on."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="knitcap",
    help="A dual-arm robot learns to put a knit cap on a head (head-centric policy search).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
study_app = typer.Typer(help="The paper's experiments (§VII): tables and figures.", no_args_is_help=True)
sessions_app = typer.Typer(help="Inspect and export learning sessions in a store.", no_args_is_help=True)
plot_app = typer.Typer(help="Figures of stored sessions.", no_args_is_help=True)
app.add_typer(study_app, name="study")
app.add_typer(sessions_app, name="sessions")
app.add_typer(plot_app, name="plot")
