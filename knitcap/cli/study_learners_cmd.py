"""``knitcap study learners`` (the toy family) and ``learners-toy`` (the project's toy): the paper's
learner against the failure-structure learner (the cloth world's is ``cloth-learners``).

Commands register on :data:`knitcap.cli.app.study_app` when imported; heavy imports live inside
the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import study_app
from knitcap.errors import KnitcapError

_ANGLE = re.compile(r"^\s*(?:(?P<k>[0-9.]+)\s*\*?\s*)?pi\s*(?:/\s*(?P<d>[0-9.]+))?\s*$")


def parse_angle(text: str, name: str) -> float:
    """A number of radians, or a multiple of pi as people write it (``pi/4``, ``3pi/16``, ``0.5*pi``)."""
    m = _ANGLE.match(text.lower())
    try:
        if m:
            k = float(m["k"]) if m["k"] else 1.0
            d = float(m["d"]) if m["d"] else 1.0
            value = k * math.pi / d
        else:
            value = float(text)
    except (ValueError, ZeroDivisionError):
        raise KnitcapError(f"{name} must be an angle in radians such as 0.39 or pi/8, got {text!r}") from None
    if not math.isfinite(value):
        raise KnitcapError(f"{name} must be finite, got {text!r}")
    return value


def parse_settings(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` pairs of the failure-structure learner's flat parameters
    (:class:`~knitcap.learn.config.FailureSettings`), typed by their definitions."""
    from knitcap.learn.config import SURROGATE_SETTINGS, params_of

    known = {p.name: p for p in params_of(SURROGATE_SETTINGS["failure-structure"])}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or not name:
            raise KnitcapError(f"--set takes NAME=VALUE, got {item!r}")
        p = known.get(name)
        if p is None:
            raise KnitcapError(
                f"--set: unknown parameter {name!r}; the failure-structure learner takes {', '.join(known)}"
            )
        try:
            value: Any = p.kind(text) if p.kind is not float else parse_angle(text, f"--set {name}")
        except ValueError:
            raise KnitcapError(f"--set {name} must be {p.kind.__name__}, got {text!r}") from None
        out[name] = p.check(value, f"--set {name}")
    return out


@study_app.command("learners")
def learners_cmd(
    out: Path = typer.Option(..., "--out", help="Directory for sessions.csv, the tables and the figures."),
    family: str = typer.Option("tuning", "--family", help="tuning | held-out (never tune on held-out)."),
    worlds: int = typer.Option(20, "--worlds", help="How many worlds of the family (from --first-world)."),
    first_world: int = typer.Option(0, "--first-world", help="The first world's index."),
    sessions: int = typer.Option(5, "--sessions", help="Sessions per world and learner (paired by seed)."),
    learners: str = typer.Option(
        "paper,failure", "--learners", help="Comma-separated: paper, failure, failure-window, none, lq."
    ),
    seed: int = typer.Option(
        1, "--seed", help="Study seed (each session's seed is derived from it and the world)."
    ),
    max_rollouts: int = typer.Option(300, "--max-rollouts", help="Budget of real rollouts per session."),
    sigma_delay: str | None = typer.Option(
        None, "--sigma-delay", help="Give every world this delay (rad, e.g. pi/4) instead of its own."
    ),
    label_noise: float | None = typer.Option(
        None, "--label-noise", help="Give every world this label noise (0-1) instead of its own."
    ),
    settings: list[str] = typer.Option(
        [], "--set", help="A failure-structure parameter NAME=VALUE (e.g. failure_window=0.5); repeatable."
    ),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes (default: CPUs)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Run on a Dask cluster at tcp://HOST:PORT instead."
    ),
    figures: Path | None = typer.Option(
        None, "--figures", help="Directory for the figures (default: --out)."
    ),
    report_only: bool = typer.Option(
        False, "--report-only", help="Only rebuild the tables and figures from sessions.csv."
    ),
) -> None:
    """The learners on the toy family (issue 16): a CSV row a session, tables per parameter bin, figures."""
    from knitcap.checks import check_int
    from knitcap.studies.learners_family import check_overrides, run_family_study
    from knitcap.studies.learners_family_report import write_report
    from knitcap.studies.runner import check_execution

    check_int("--worlds", worlds, 1, 1_000_000)
    check_int("--first-world", first_world, 0, 10**9)
    check_execution(workers, scheduler)
    names = [n.strip() for n in learners.split(",") if n.strip()]
    overrides = check_overrides(
        None if sigma_delay is None else parse_angle(sigma_delay, "--sigma-delay"), label_noise
    )
    params = parse_settings(settings)
    if not report_only:
        n = run_family_study(
            family,
            list(range(first_world, first_world + worlds)),
            sessions,
            names,
            out,
            overrides=overrides,
            study_seed=seed,
            max_rollouts=max_rollouts,
            params=params,
            workers=check_execution(workers, scheduler),
            scheduler=scheduler,
        )
        typer.echo(f"ran {n} sessions into {out / 'sessions.csv'}", err=True)
    paths = write_report(out, family, figures, max_rollouts)
    typer.echo(paths[0].read_text(encoding="utf-8"), nl=False)
    typer.echo(f"wrote {', '.join(str(p) for p in paths)}", err=True)


@study_app.command("learners-toy")
def learners_toy_cmd(
    headline: int = typer.Option(1000, "--headline", help="Sessions per headline setting (half at pi/8)."),
    robustness: int = typer.Option(150, "--robustness", help="Sessions per robustness setting."),
    seed: int = typer.Option(1, "--seed", help="Study seed."),
    chunk: int = typer.Option(10, "--chunk", help="Sessions per task."),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes (default: CPUs)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Run on a Dask cluster at tcp://HOST:PORT instead."
    ),
    out: Path = typer.Option(
        Path("docs/results/learners-data"), "--out", help="Directory for the sessions CSV and the tables."
    ),
    figures: Path = typer.Option(Path("docs/figures"), "--figures", help="Directory for the figures."),
    report_only: bool = typer.Option(
        False, "--report-only", help="Only rebuild the tables and figures from the CSV."
    ),
) -> None:
    """The learners on the project's toy (docs/results/learners.md): headline and robustness panel."""
    from knitcap.checks import check_int, check_seed
    from knitcap.studies.learners import (
        SESSIONS_CSV,
        all_settings,
        load_study,
        markdown_table,
        run_study,
        write_all,
    )
    from knitcap.studies.runner import check_execution

    check_int("--headline", headline, 1, 10**6)
    check_int("--robustness", robustness, 1, 10**6)
    check_int("--chunk", chunk, 1, 10**6)
    check_seed("--seed", seed)
    nworkers = check_execution(workers, scheduler)
    settings = all_settings(headline, robustness)
    path = out / SESSIONS_CSV
    if report_only:
        if not path.exists():
            raise KnitcapError(f"{path} does not exist: run the study first")
        res = load_study(path, settings, seed)
    else:
        res = run_study(
            settings,
            headline,
            study_seed=seed,
            workers=nworkers,
            scheduler=scheduler,
            chunk=chunk,
            csv_path=path,
        )
    paths = write_all(res, out, figures)
    typer.echo(markdown_table(res))
    typer.echo(f"wrote {', '.join(str(p) for p in paths)}", err=True)
