"""Export: a console session's files in ``OUT/session-<id>/`` (paper §VII-C).

* ``rollouts.csv``, ``rollouts.json``: every rollout of the session (:mod:`knitcap.learn.export`);
* ``session.json`` (``knitcap.console-session/1``): progress, mean, best rollout, the evaluations'
  tallies and every journal event (each press of the operator);
* ``optimized-trajectory.json`` (``knitcap.trajectory/1``) and ``optimized-trajectory.ros.json``:
  the optimizer's mean as a trajectory on the session's head;
* ``reward.svg``, ``paths.svg``, ``head.svg``: the live figures (:mod:`knitcap.console.figures`).

Every file is written atomically (:mod:`knitcap.fileio`); no request names a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from knitcap.console import evaluation as evaluation_mode
from knitcap.console import figures
from knitcap.console.views import Console

SESSION_SCHEMA = "knitcap.console-session/1"


def session_document(con: Console) -> dict[str, Any]:
    """``session.json``: the open session, its evaluations and its journal (called under the lock)."""
    s = con.session
    res = s.result()
    evaluations = []
    last = con.evaluation
    for ev in con.journal.events(s.id, kind="evaluation"):
        n = int(ev.job.split(":")[1])
        if last is not None and last.id == n:
            summary = evaluation_mode.summary(last, con.board.trials(n))
        else:
            summary = evaluation_mode.stored_summary(con.journal, s.id, n)
        evaluations.append({k: v for k, v in summary.items() if k != "jobs"})
    return {
        "schema": SESSION_SCHEMA,
        "session": s.id,
        "finished": s.finished,
        "solved": s.solved,
        "stop_reason": s.stop_reason,
        "rollouts": s.n_rollouts,
        "generations": s.generation,
        "config": s.config.to_flat(),
        "mean": [float(c) for c in s.mean],
        "best_f": res.best_f,
        "best_controls": res.best_controls,
        "evaluations": evaluations,
        "events": [
            {"job": e.job, "kind": e.kind, "at": e.at, "data": e.data} for e in con.journal.events(s.id)
        ],
    }


def write_session(con: Console, folder: Path) -> None:
    """The session's data files (module docstring), under the console's lock."""
    from knitcap.fileio import write_json_atomic
    from knitcap.learn.export import export_rollouts
    from knitcap.policy.export import save_trajectory

    s = con.session
    folder.mkdir(parents=True, exist_ok=True)
    export_rollouts(con.store, s.id, folder / "rollouts.csv", "csv")
    export_rollouts(con.store, s.id, folder / "rollouts.json", "json")
    write_json_atomic(session_document(con), folder / "session.json")
    traj = con.trajectory_of(s.mean)
    save_trajectory(traj, folder / "optimized-trajectory.json")
    save_trajectory(traj, folder / "optimized-trajectory.ros.json", fmt="ros")


def write_figures(data: dict[str, Any], folder: Path) -> None:
    """The live figures of a :func:`~knitcap.console.views.figure_data` snapshot, as SVG files."""
    from knitcap.fileio import write_bytes_atomic

    for name in figures.FIGURES:
        write_bytes_atomic(figures.render(name, data), folder / f"{name}.svg")


def files_in(folder: Path, root: Path) -> list[str]:
    """The files of ``folder``, relative to ``root``."""
    return sorted(str(p.relative_to(root)) for p in folder.iterdir() if p.is_file())
