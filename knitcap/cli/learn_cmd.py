"""``knitcap learn``: a learning session in a world, every rollout stored (paper §V-VII).

Heavy imports live inside the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import app
from knitcap.cli.common import console, open_store, read_head
from knitcap.errors import Interrupted, KnitcapError

WORLD_OPTIONS = ("world", "head", "policy_head", "world_param")
"""Options that define the world; with --resume they come from the store."""


def _build_world(name: str, params: dict[str, Any]) -> Any:
    from knitcap.worlds import make_world

    return make_world(name, **params)


def _parse_world_params(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs; VALUE is read as JSON when it parses (numbers, true, objects), else text."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise KnitcapError(f"--world-param must be KEY=VALUE with a parameter name as KEY, got {item!r}")
        try:
            out[key] = json.loads(value, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
        except ValueError:
            out[key] = value
    return out


def _session_options() -> list[inspect.Parameter]:
    """One option per session parameter of :func:`knitcap.learn.config.session_params` (the only
    definition of each default and bound): given ones only reach the configuration."""
    from rich.markup import escape

    from knitcap.learn.config import session_params, surrogates_taking

    params = []
    for p in session_params():
        names = [p.cli_flag] + ([p.short] if p.short else [])
        kind: Any = p.kind
        help_text = p.help
        if p.choices:
            help_text += f" ({' | '.join(p.choices)})"
        users = surrogates_taking(p.name)
        if users:
            help_text += f"; for the surrogate{'s' if len(users) > 1 else ''} {', '.join(users)}"
        if p.seed:
            help_text += ". Default: drawn at random, printed and stored"
        else:
            help_text += f". Default: {p.default_text}"
        option = typer.Option(None, *names, help=escape(help_text + "."), show_default=False)
        params.append(
            inspect.Parameter(p.name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=kind | None)
        )
    return params


def learn(
    ctx: typer.Context,
    db: Path = typer.Option(..., "--db", help="SQLite session store (created if missing)."),
    world: str | None = typer.Option(
        None, "--world", help="World to learn in (toy | cloth). Default: toy.", show_default=False
    ),
    head: Path | None = typer.Option(
        None, "--head", help="Head model (knitcap.head/1 JSON) for worlds using one (cloth)."
    ),
    policy_head: Path | None = typer.Option(
        None,
        "--policy-head",
        help="cloth: a head model for the policy space apart from the physics head --head "
        "(e.g. the perceived head from fit-head, as on a robot).",
    ),
    world_param: list[str] | None = typer.Option(
        None, "--world-param", help="A world parameter KEY=VALUE (repeatable), e.g. sigma_delay=0.2."
    ),
    pace: float = typer.Option(0.0, "--pace", help="Seconds to wait per rollout (rehearsal)."),
    resume: str | None = typer.Option(None, "--resume", help="Continue session ID or 'latest'."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON (last line)."),
    **session: Any,
) -> None:
    """Learn a policy with Active-CMA-ES and a surrogate; every rollout is stored in --db."""
    from knitcap import seeds
    from knitcap.checks import check_float
    from knitcap.learn.config import SessionConfig, session_params
    from knitcap.learn.session import LearningSession
    from knitcap.worlds import DEFAULT_WORLD

    pace = check_float("--pace", pace, 0.0, 3600.0)
    given = {name: value for name, value in session.items() if value is not None}
    if resume is not None:
        flags = {p.name: p.cli_flag for p in session_params()}
        world_given = {
            "world": world is not None,
            "head": head is not None,
            "policy_head": policy_head is not None,
            "world_param": bool(world_param),
        }
        named = [flags[k] for k in given] + ["--" + k.replace("_", "-") for k, v in world_given.items() if v]
        if named:
            raise KnitcapError(
                f"{', '.join(named)}: fixed by the stored session; only run-time flags "
                "(--pace, --json) may be given with --resume"
            )
        store = open_store(db, create=False)
        try:
            rec = store.session(store.resolve(resume))
            world_now = _build_world(rec.world, dict(rec.world_params))
            session_obj = LearningSession.resume(store, rec.id, world=world_now)
            if session_obj.replay_note is not None:
                typer.echo(f"note: session {rec.id}: {session_obj.replay_note}", err=True)
            result = _run(session_obj, pace=pace, quiet=json_out, db=db)
        finally:
            store.close()
    else:
        # everything is checked (the configuration, the world and its heads) before the store is
        # created, so that a refused command leaves no file behind
        config = SessionConfig.from_flat({"seed": 0, **given}, flags=True)
        name = world or DEFAULT_WORLD
        world_params: dict[str, Any] = _parse_world_params(world_param or [])
        for option, key, path in (("--head", "head", head), ("--policy-head", "policy_head", policy_head)):
            if path is not None:
                read_head(path, option)  # readable, a knitcap head, in range: checked and named here
                world_params[key] = str(path.resolve())
        w = _build_world(name, world_params)
        if "seed" not in given:
            config = dataclasses.replace(config, seed=seeds.resolve(None))
        store = open_store(db, create=True)
        try:
            session_obj = LearningSession.create(w, config, store, world_name=name, world_params=world_params)
            result = _run(session_obj, pace=pace, quiet=json_out, db=db)
        finally:
            store.close()
    if json_out:
        print(json.dumps(result.to_json()))
    else:
        _print_summary(result)


def _register() -> None:
    """``learn``'s signature: the fixed options above and one option per session parameter."""
    sig = inspect.signature(learn)
    fixed = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    learn.__signature__ = sig.replace(parameters=fixed + _session_options())  # type: ignore[attr-defined]
    app.command("learn")(learn)


_register()


def _run(session: Any, *, pace: float, quiet: bool, db: Path) -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    try:
        if quiet:
            return session.run(pace=pace)
        total = session.config.max_rollouts
        with Progress(
            TextColumn("[bold]session {task.fields[sid]}[/] gen {task.fields[gen]}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("best f {task.fields[best]}"),
            TimeElapsedColumn(),
            transient=False,
        ) as bar:
            task = bar.add_task(
                "learn",
                total=total,
                completed=session.n_rollouts,
                sid=session.id,
                gen=session.generation,
                best="-",
            )

            def update(s: Any) -> None:
                best = "-" if s.result().best_f is None else f"{s.result().best_f:.3f}"
                bar.update(task, completed=s.n_rollouts, gen=s.generation, best=best)

            result = session.run(pace=pace, progress=update)
            bar.update(task, completed=result.rollouts)
            return result
    except KeyboardInterrupt:
        raise Interrupted(
            f"every finished rollout is stored; continue with: knitcap learn --db {db} --resume {session.id}"
        ) from None


def _print_summary(result: Any) -> None:
    c = console()
    state = "[green]solved[/]" if result.solved else f"[yellow]not solved[/] ({result.stop_reason})"
    c.print(
        f"session {result.session}: {state} after {result.rollouts} rollouts, "
        f"{result.generations} generations"
    )
    c.print("mean (rad): " + " ".join(f"{v:.4f}" for v in result.mean))
    if result.best_f is not None:
        c.print(f"best f: {result.best_f:.4f}")
