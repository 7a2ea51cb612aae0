"""``knitcap learn``, ``knitcap sessions list|show|export`` and ``knitcap plot session`` (paper §V-VII).

Heavy imports live inside the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import app, plot_app, sessions_app
from knitcap.errors import KnitcapError

# options that define a session; with --resume they come from the store and may not be given
CONFIG_OPTIONS = (
    "world",
    "n",
    "sigma0",
    "lam",
    "surrogate",
    "k",
    "lambda_pre",
    "replace_fraction",
    "c_contact",
    "seed",
    "max_rollouts",
    "head",
    "policy_head",
)


def _console():
    """A rich console; wide when the output is not a terminal, so tables are not cut."""
    from rich.console import Console

    c = Console()
    return c if c.is_terminal else Console(width=200)


def _open_store(db: Path, *, create: bool):
    from knitcap.store import Store

    if not create and not db.exists():
        raise KnitcapError(f"no session store at {db}")
    return Store(db, create=create)


def _build_world(name: str, head: str | None, params: dict[str, Any]) -> Any:
    from knitcap.worlds import world_class

    cls = world_class(name)
    model = None
    if head is not None:
        from knitcap.head.model import load_head

        model = load_head(head)
    try:
        return cls.create(head=model, **params)
    except TypeError as exc:  # a parameter this world does not take
        raise KnitcapError(
            f"the {name} world does not take {', '.join(params) or 'these parameters'} ({exc})"
        ) from None


@app.command("learn")
def learn(
    ctx: typer.Context,
    db: Path = typer.Option(..., "--db", help="SQLite session store (created if missing)."),
    world: str = typer.Option("toy", "--world", help="World to learn in (see knitcap.worlds.WORLDS)."),
    n: int = typer.Option(6, "--N", help="Number of B-spline control points."),
    sigma0: float = typer.Option(math.pi / 8, "--sigma0", help="Initial CMA-ES step size (rad)."),
    lam: int | None = typer.Option(None, "--lambda", help="Population size (default 4 + 3 ln N)."),
    surrogate: str = typer.Option(
        "preselect", "--surrogate", help="none | preselect | replace | lq | failure-structure."
    ),
    k: int = typer.Option(2, "--k", help="Neighbours of the kNN surrogate."),
    lambda_pre: int = typer.Option(60, "--lambda-pre", help="Candidates drawn for preselection."),
    replace_fraction: float = typer.Option(1 / 3, "--replace-fraction", help="Share of rollouts replaced."),
    c_contact: float = typer.Option(0.1, "--c-contact", help="c_contact of eq. (6)."),
    seed: int | None = typer.Option(None, "--seed", help="Session seed (random if not given)."),
    max_rollouts: int = typer.Option(300, "--max-rollouts", help="Budget of real rollouts."),
    pace: float = typer.Option(0.0, "--pace", help="Seconds to wait per rollout (rehearsal)."),
    head: Path | None = typer.Option(
        None, "--head", help="Head model (knitcap.head/1 JSON) for worlds using one."
    ),
    policy_head: Path | None = typer.Option(
        None,
        "--policy-head",
        help="cloth: a head model for the policy space apart from the physics head --head "
        "(e.g. the perceived head from fit-head, as on a robot).",
    ),
    resume: str | None = typer.Option(None, "--resume", help="Continue session ID or 'latest'."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON (last line)."),
) -> None:
    """Learn a policy with Active-CMA-ES and a surrogate; every rollout is stored in --db."""
    from knitcap.learn.session import LearningSession, SessionConfig

    if not (math.isfinite(pace) and pace >= 0):
        raise KnitcapError(f"--pace must be >= 0 seconds, got {pace}")
    store = _open_store(db, create=resume is None)
    try:
        if resume is not None:
            flags = {p.name: p.opts[0] for p in ctx.command.params}
            given = [
                flags[name]
                for name in CONFIG_OPTIONS
                if getattr(ctx.get_parameter_source(name), "name", None) == "COMMANDLINE"
            ]
            if given:
                raise KnitcapError(
                    f"{', '.join(given)}: fixed by the stored session; only run-time flags "
                    "(--pace, --json) may be given with --resume"
                )
            session = LearningSession.resume(store, resume)
        else:
            if seed is None:
                import secrets

                seed = secrets.randbelow(2**31)
            world_params: dict[str, Any] = {}
            if head is not None:
                world_params["head"] = str(head.resolve())
            extra: dict[str, Any] = {}
            if policy_head is not None:
                from knitcap.head.model import load_head

                extra["policy_head"] = load_head(policy_head)
                world_params["policy_head"] = str(policy_head.resolve())
            w = _build_world(world, world_params.get("head"), extra)
            config = SessionConfig(
                n_controls=n,
                sigma0=sigma0,
                popsize=lam,
                surrogate=surrogate,
                k=k,
                lambda_pre=lambda_pre,
                replace_fraction=replace_fraction,
                c_contact=c_contact,
                seed=seed,
                max_rollouts=max_rollouts,
            )
            session = LearningSession.create(w, config, store, world_name=world, world_params=world_params)
        result = _run(session, pace=pace, quiet=json_out, db=db)
    finally:
        store.close()
    if json_out:
        print(json.dumps(result.to_json()))
    else:
        _print_summary(result)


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
        print(
            f"knitcap: interrupted; every finished rollout is stored. Continue with: "
            f"knitcap learn --db {db} --resume {session.id}",
            file=sys.stderr,
        )
        raise


def _print_summary(result: Any) -> None:
    c = _console()
    state = "[green]solved[/]" if result.solved else f"[yellow]not solved[/] ({result.stop_reason})"
    c.print(
        f"session {result.session}: {state} after {result.rollouts} rollouts, "
        f"{result.generations} generations"
    )
    c.print("mean (rad): " + " ".join(f"{v:.4f}" for v in result.mean))
    if result.best_f is not None:
        c.print(f"best f: {result.best_f:.4f}")


# -- sessions -----------------------------------------------------------------------------------


def _session_summary(store: Any, rec: Any) -> dict[str, Any]:
    rollouts = store.rollouts(rec.id)
    done = [r for r in rollouts if r.status == "done"]
    gens = [g for g in store.generations(rec.id) if g.gen > 0]
    return {
        "session": rec.id,
        "world": rec.world,
        "surrogate": rec.config.get("surrogate"),
        "N": rec.config.get("n_controls"),
        "seed": rec.config.get("seed"),
        "status": rec.status,
        "stop_reason": rec.stop_reason,
        "solved": rec.solved,
        "rollouts": len(done),
        "pending": len(rollouts) - len(done),
        "generations": len(gens),
        "best_f": min((r.f for r in done), default=None),
        "mean": gens[-1].mean if gens else store.generations(rec.id)[0].mean,
        "created_at": rec.created_at,
        "updated_at": rec.updated_at,
    }


@sessions_app.command("list")
def sessions_list(
    db: Path = typer.Option(..., "--db", help="SQLite session store."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """List the sessions of a store."""
    with _open_store(db, create=False) as store:
        rows = [_session_summary(store, rec) for rec in store.sessions()]
    if json_out:
        print(json.dumps(rows))
        return
    from rich.table import Table

    t = Table(
        "id", "world", "surrogate", "N", "seed", "status", "solved", "rollouts", "gens", "best f", "created"
    )
    for r in rows:
        t.add_row(
            str(r["session"]),
            r["world"],
            str(r["surrogate"]),
            str(r["N"]),
            str(r["seed"]),
            r["status"] + (f" ({r['stop_reason']})" if r["stop_reason"] else ""),
            "yes" if r["solved"] else "no",
            str(r["rollouts"]),
            str(r["generations"]),
            "-" if r["best_f"] is None else f"{r['best_f']:.3f}",
            r["created_at"][:19],
        )
    _console().print(t)


@sessions_app.command("show")
def sessions_show(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = typer.Option(..., "--db", help="SQLite session store."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Show one session: configuration, world, result and each generation."""
    with _open_store(db, create=False) as store:
        sid = store.resolve(ref)
        rec = store.session(sid)
        summary = _session_summary(store, rec)
        gens = store.generations(sid)
        rollouts = store.rollouts(sid)
    per_gen = []
    for g in gens:
        if g.gen == 0:
            continue
        fs = [r.f for r in rollouts if r.gen == g.gen and r.f is not None]
        per_gen.append(
            {
                "generation": g.gen,
                "told": g.told,
                "n_real": g.n_real,
                "n_model": g.n_model,
                "sigma": g.sigma,
                "mean": g.mean,
                "mean_f": sum(fs) / len(fs) if fs else None,
                "successes": sum(
                    1 for r in rollouts if r.gen == g.gen and r.outcome in ("successful", "perfect")
                ),
            }
        )
    data = {
        **summary,
        "config": rec.config,
        "world_params": rec.world_params,
        "world_details": rec.world_details,
        "result": rec.result,
        "generation_log": per_gen,
    }
    if json_out:
        print(json.dumps(data))
        return
    from rich.table import Table

    c = _console()
    c.print(
        f"[bold]session {sid}[/] world {rec.world}, {rec.status}"
        + (f" ({rec.stop_reason}, {'solved' if rec.solved else 'not solved'})" if rec.finished else "")
    )
    cfg = rec.config
    c.print(
        f"N={cfg['n_controls']} sigma0={cfg['sigma0']:.4f} lambda={cfg['popsize'] or 'default'} "
        f"surrogate={cfg['surrogate']} k={cfg['k']} lambda_pre={cfg['lambda_pre']} "
        f"replace_fraction={cfg['replace_fraction']:.3f} c_contact={cfg['c_contact']} seed={cfg['seed']} "
        f"max_rollouts={cfg['max_rollouts']} stop={cfg['stop_rule']}"
    )
    c.print(
        f"rollouts {summary['rollouts']} (+{summary['pending']} pending), best f "
        + ("-" if summary["best_f"] is None else f"{summary['best_f']:.4f}")
    )
    t = Table("gen", "real", "model", "mean f", "successes", "sigma", "mean")
    for g in per_gen:
        t.add_row(
            str(g["generation"]),
            str(g["n_real"]),
            str(g["n_model"]),
            "-" if g["mean_f"] is None else f"{g['mean_f']:.3f}",
            str(g["successes"]),
            f"{g['sigma']:.4f}",
            " ".join(f"{v:.3f}" for v in g["mean"]),
        )
    c.print(t)


@sessions_app.command("export")
def sessions_export(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = typer.Option(..., "--db", help="SQLite session store."),
    fmt: str = typer.Option("csv", "--format", help="csv | json | parquet."),
    out: Path = typer.Option(..., "--out", help="Output file."),
) -> None:
    """Export a session's rollouts, one row a rollout."""
    from knitcap.learn.export import export_rollouts

    with _open_store(db, create=False) as store:
        sid = store.resolve(ref)
        n = export_rollouts(store, sid, out, fmt)
    print(f"wrote {n} rollouts of session {sid} to {out}")


@plot_app.command("session")
def plot_session_cmd(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = typer.Option(..., "--db", help="SQLite session store."),
    out: Path = typer.Option(..., "--out", help="Output PNG."),
) -> None:
    """Fig. 10 (average reward per generation) beside Fig. 9-style paths on the toy's regions."""
    from knitcap.learn.plots import plot_session

    with _open_store(db, create=False) as store:
        sid = store.resolve(ref)
        plot_session(store, sid, out)
    print(f"wrote {out}")
