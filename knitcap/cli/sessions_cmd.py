"""``knitcap sessions list|show|export`` and ``knitcap plot session``: reading a session store.

They open the store read-only (:class:`knitcap.store.Store` with ``readonly=True``): a store in a
read-only file or folder can be read, and no byte of it (side files included) ever changes. A
damaged row is one line naming the session and the field. Outputs are checked before the store
is read (:func:`knitcap.fileio.output_target`): never the store itself, the format from the suffix.
Heavy imports live inside the command functions so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import plot_app, sessions_app
from knitcap.cli.common import console, open_store, status
from knitcap.errors import StoreError

# -- sessions -----------------------------------------------------------------------------------


def _config(store: Any, rec: Any) -> Any:
    """The session's :class:`~knitcap.learn.config.SessionConfig`; one that does not read is a
    damaged row (one line naming the session and the field)."""
    from knitcap.errors import KnitcapError
    from knitcap.learn.config import SessionConfig

    try:
        return SessionConfig.from_dict(rec.config)
    except (KnitcapError, KeyError, TypeError, ValueError) as exc:
        raise StoreError(
            f"session {rec.id} in {store.path} is damaged: sessions.config does not read "
            f"({' '.join(str(exc).split())}); nothing was changed (restore the store from a backup, "
            "or use the other sessions)"
        ) from None


def _flat_config(store: Any, rec: Any) -> dict[str, Any]:
    """The stored configuration in flat names (``knitcap learn``'s), with what the session
    resolved when it was created (the stop rule, x0, the library versions)."""
    flat = _config(store, rec).to_flat()
    for key in ("stop_rule", "x0", "versions"):
        if key in rec.config:
            flat[key] = rec.config[key]
    return flat


def _session_summary(store: Any, rec: Any) -> dict[str, Any]:
    cfg = _config(store, rec)
    rollouts = store.rollouts(rec.id)
    done = [r for r in rollouts if r.status == "done"]
    all_gens = store.generations(rec.id)
    if not all_gens:
        raise StoreError(
            f"session {rec.id} in {store.path} is damaged: it has no generation 0 (its initial state); "
            "nothing was changed (restore the store from a backup, or use the other sessions)"
        )
    gens = [g for g in all_gens if g.gen > 0]
    return {
        "session": rec.id,
        "world": rec.world,
        "surrogate": cfg.surrogate.name,
        "N": cfg.n_controls,
        "seed": cfg.seed,
        "status": rec.status,
        "stop_reason": rec.stop_reason,
        "solved": rec.solved,
        "rollouts": len(done),
        "pending": len(rollouts) - len(done),
        "generations": len(gens),
        "best_f": min((r.f for r in done), default=None),
        "mean": gens[-1].mean if gens else all_gens[0].mean,
        "created_at": rec.created_at,
        "updated_at": rec.updated_at,
    }


def _num(value: Any, spec: str) -> str:
    """A stored number formatted with ``spec``; anything else (a hand-edited config) as written."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return format(value, spec)
    return "-" if value is None else str(value)


def _db_option() -> Any:
    return typer.Option(..., "--db", help="SQLite session store (only read; read-only files work).")


@sessions_app.command("list")
def sessions_list(
    db: Path = _db_option(),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """List the sessions of a store."""
    with open_store(db, create=False, readonly=True) as store:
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
            _num(r["best_f"], ".3f"),
            r["created_at"][:19],
        )
    console().print(t)


@sessions_app.command("show")
def sessions_show(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = _db_option(),
    json_out: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Show one session: configuration, world, result and each generation."""
    with open_store(db, create=False, readonly=True) as store:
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
        "config": _flat_config(store, rec),
        "world_params": rec.world_params,
        "world_details": rec.world_details,
        "result": rec.result,
        "generation_log": per_gen,
    }
    if json_out:
        print(json.dumps(data))
        return
    from rich.markup import escape
    from rich.table import Table

    c = console()
    c.print(
        f"[bold]session {sid}[/] world {escape(rec.world)}, {rec.status}"
        + (
            f" ({escape(str(rec.stop_reason))}, {'solved' if rec.solved else 'not solved'})"
            if rec.finished
            else ""
        )
    )
    flat = {k: v for k, v in _flat_config(store, rec).items() if k not in ("x0", "versions")}
    c.print(escape(" ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in flat.items())))
    c.print(
        f"rollouts {summary['rollouts']} (+{summary['pending']} pending), "
        f"best f {_num(summary['best_f'], '.4f')}"
    )
    t = Table("gen", "real", "model", "mean f", "successes", "sigma", "mean")
    for g in per_gen:
        t.add_row(
            str(g["generation"]),
            str(g["n_real"]),
            str(g["n_model"]),
            _num(g["mean_f"], ".3f"),
            str(g["successes"]),
            f"{g['sigma']:.4f}",
            " ".join(f"{v:.3f}" for v in g["mean"]),
        )
    c.print(t)


@sessions_app.command("export")
def sessions_export(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = _db_option(),
    fmt: str | None = typer.Option(
        None, "--format", help="csv | json | parquet (default: from --out's suffix; csv for '-')."
    ),
    out: Path = typer.Option(..., "--out", help="Output file (.csv, .json, .parquet), or - for stdout."),
) -> None:
    """Export a session's rollouts, one row a rollout."""
    from knitcap.fileio import output_target, store_files
    from knitcap.learn.export import EXPORT_FORMATS, rollouts_bytes

    target = output_target(
        out, formats=EXPORT_FORMATS, fmt=fmt, default="csv", inputs={"--db": store_files(db)}
    )
    with open_store(db, create=False, readonly=True) as store:
        sid = store.resolve(ref)
        _session_summary(store, store.session(sid))  # a damaged session is refused, not half exported
        data, n = rollouts_bytes(store, sid, target.format)
    target.write_bytes(data)
    status(f"wrote {n} rollouts of session {sid} to {target.display} ({target.format})", target)


@plot_app.command("session")
def plot_session_cmd(
    ref: str = typer.Argument(..., metavar="ID|latest"),
    db: Path = _db_option(),
    out: Path = typer.Option(..., "--out", help="Output PNG."),
) -> None:
    """Fig. 10 (average reward per generation) beside Fig. 9-style paths on the toy's regions."""
    from knitcap.fileio import Format, output_target, store_files

    target = output_target(
        out, formats=(Format("png", (".png",), binary=True),), inputs={"--db": store_files(db)}, stdout=False
    )
    from knitcap.studies.session_figure import plot_session

    with open_store(db, create=False, readonly=True) as store:
        sid = store.resolve(ref)
        with target.writing() as tmp:
            plot_session(store, sid, tmp)
    status(f"wrote {target.display}", target)
