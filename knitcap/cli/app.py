"""The typer application objects that the command modules register their commands on.

``knitcap`` and each group without a command print their usage on stderr and exit with code 2
(:class:`NoCommand`, handled by :func:`knitcap.cli.main`); ``--help`` prints it on stdout, exit 0.
"""

from __future__ import annotations

from typing import Any

import typer


class NoCommand(Exception):
    """``knitcap`` or a command group was called without a command."""

    def __init__(self, ctx: Any) -> None:
        super().__init__("no command given")
        self.ctx = ctx


def _need_command(ctx: typer.Context) -> None:
    if ctx.invoked_subcommand is None and not ctx.resilient_parsing:
        raise NoCommand(ctx)


def _root(
    ctx: typer.Context,
    debug: bool = typer.Option(
        False,
        "--debug",
        help="On an internal error, print its traceback too (also KNITCAP_DEBUG=1). Accepted anywhere.",
    ),
) -> None:
    _need_command(ctx)


def _group(help_text: str) -> typer.Typer:
    return typer.Typer(help=help_text, invoke_without_command=True, callback=_need_command)


app = typer.Typer(
    name="knitcap",
    invoke_without_command=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
ROOT_HELP = (
    "A dual-arm robot learns to put a knit cap on a head (head-centric policy search).\n\n"
    "Exit codes: 0 success; 2 bad usage or a bad value (one line on stderr); 1 an internal error; "
    "130 interrupted. Without a command: this usage, on stderr, exit code 2."
)
app.callback(help=ROOT_HELP)(_root)
study_app = _group("The paper's experiments (§VII): tables and figures.")
sessions_app = _group("Inspect and export learning sessions in a store.")
plot_app = _group("Figures of stored sessions.")
app.add_typer(study_app, name="study")
app.add_typer(sessions_app, name="sessions")
app.add_typer(plot_app, name="plot")
