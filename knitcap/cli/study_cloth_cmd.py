"""``knitcap study cloth-*``: the cloth world's studies (issue 15), on local processes or on Dask.

Every command takes ``--workers W`` (local processes, default: one a core) or ``--scheduler
tcp://HOST:PORT`` (a Dask cluster), ``--seed`` (the study's seed), ``--deterministic`` (the nominal
world, without the robot's variability) and ``--out DIR``; it appends its rows to a CSV under DIR
as each task finishes, so a study started again with the same options resumes where it stopped.
Heavy imports live inside the commands so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import study_app
from knitcap.errors import KnitcapError

WORKERS_HELP = "Local worker processes (default: one a core)."
SCHEDULER_HELP = "Run on a Dask cluster at tcp://HOST:PORT instead (dask scheduler / dask worker)."
DETERMINISTIC_HELP = "The nominal world: no variability (placement, friction, cap, perception) per rollout."

# The options several studies share (one OptionInfo each: typer reads, never changes, a default).
WORKERS = typer.Option(None, "--workers", help=WORKERS_HELP)
SCHEDULER = typer.Option(None, "--scheduler", help=SCHEDULER_HELP)
DETERMINISTIC = typer.Option(False, "--deterministic", help=DETERMINISTIC_HELP)
PARAM = typer.Option(None, "--param", help="KEY=VALUE cloth-world parameter (repeatable).")
POLICIES = typer.Option(None, "--policies", help="sessions.csv of a cloth-learners study.")
CONTROLS = typer.Option(None, "--controls", help="A policy's control points (repeatable).")
COUNT = typer.Option(5, "--count", help="Policies taken from --policies (paper sessions that stopped).")
MIN_SUCCESS = typer.Option(0.5, "--min-success", help="Only --policies with this final success rate.")


def _params(items: list[str] | None, name: str = "--param") -> dict[str, Any]:
    """KEY=VALUE pairs (VALUE as JSON, else text) to a dict of world parameters."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise KnitcapError(f"{name} must be KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _world_params(deterministic: bool, params: list[str] | None) -> dict[str, Any]:
    from knitcap.studies.cloth.common import world_params

    extra = _params(params)
    if deterministic and "variability" in extra:
        raise KnitcapError("give either --deterministic or --param variability=..., not both")
    return world_params(deterministic, **extra)


def _check(workers: int | None, scheduler: str | None, seed: int, out: Path | None = None) -> int:
    """Check the options every study shares (the output folder first: nothing is computed for a
    folder that cannot be written) and return the number of local workers."""
    from knitcap.checks import check_seed
    from knitcap.studies.runner import check_execution

    if out is not None:
        from knitcap.fileio import output_dir

        output_dir(out, option="--out")
    check_seed("--seed", seed)
    return check_execution(workers, scheduler)


def _check_world(params: dict[str, Any]) -> None:
    """Build the world once here, so that a bad parameter is one line before any task starts."""
    from knitcap.worlds.base import make_world

    w = make_world("cloth", **{**params, "workers": 0})
    w.close()


@study_app.command("cloth-outcome-map")
def outcome_map_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Directory for rows.csv, summary.json, the table, the figure."
    ),
    trials: int = typer.Option(20, "--trials", help="Rollouts per constant phi (seeded, randomised)."),
    phis: str | None = typer.Option(
        None, "--phis", help="Constant phi values, rad (default 0.40,0.45,...,1.30)."
    ),
    config: list[str] | None = typer.Option(
        None, "--config", help="LABEL=JSON world parameters of one row of the map (repeatable)."
    ),
    param: list[str] | None = typer.Option(None, "--param", help="KEY=VALUE world parameter for every row."),
    compare: str | None = typer.Option(
        None, "--compare", help="A,B: check that B reproduces A (band edges, overlapping intervals)."
    ),
    deterministic: bool = DETERMINISTIC,
    seed: int = typer.Option(0, "--seed", help="Study seed (trial i has the same conditions at every phi)."),
    workers: int | None = WORKERS,
    scheduler: str | None = SCHEDULER,
) -> None:
    """The probability of success against constant phi, under the robot's variability."""
    from knitcap.checks import check_int
    from knitcap.studies.cloth.common import parse_floats
    from knitcap.studies.cloth.outcome_map import DEFAULT_PHIS, MapConfig, compare_maps, run_map

    nworkers = _check(workers, scheduler, seed, out)
    check_int("--trials", trials, 1, 100_000)
    base = _world_params(deterministic, param)
    configs = []
    for item in config or []:
        label, sep, text = item.partition("=")
        if not sep or not label.strip():
            raise KnitcapError(f"--config must be LABEL=JSON, got {item!r}")
        try:
            extra = json.loads(text) if text.strip() else {}
        except json.JSONDecodeError as exc:
            raise KnitcapError(f"--config {label}: not JSON ({exc.msg})") from None
        if not isinstance(extra, dict):
            raise KnitcapError(f"--config {label}: the parameters must be a JSON object")
        configs.append(MapConfig(label.strip(), {**base, **extra}))
    if not configs:
        configs = [MapConfig("deterministic" if deterministic else "default", base)]
    for c in configs:
        _check_world(c.params)
    values = DEFAULT_PHIS if phis is None else tuple(parse_floats(phis, "--phis"))
    summary = run_map(
        out,
        configs,
        phis=values,
        trials=trials,
        seed=seed,
        workers=nworkers,
        scheduler=scheduler,
        echo=typer.echo,
    )
    if compare:
        a, sep, b = compare.partition(",")
        if not sep:
            raise KnitcapError(f"--compare must be A,B (two configuration labels), got {compare!r}")
        res = compare_maps(summary, a.strip(), b.strip())
        typer.echo(json.dumps(res))
        from knitcap.fileio import write_json_atomic

        write_json_atomic(res, out / "compare.json")
    typer.echo(f"wrote {out}/rows.csv, summary.json, cloth-outcome-map.md, cloth-outcome-map.png")


@study_app.command("cloth-learners")
def learners_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Directory for sessions.csv, summary.json, the table, the figure."
    ),
    learners: str = typer.Option(
        "paper,none,failure-structure", "--learners", help="Comma-separated: paper, none, failure-structure."
    ),
    sessions: int = typer.Option(100, "--sessions", help="Sessions per learner (paired by seed)."),
    max_rollouts: int = typer.Option(
        72, "--max-rollouts", help="Budget of rollouts per session (the paper's robot: 72)."
    ),
    trials: int = typer.Option(20, "--trials", help="Randomised rollouts of each final policy."),
    param: list[str] | None = PARAM,
    deterministic: bool = DETERMINISTIC,
    seed: int = typer.Option(0, "--seed", help="Study seed (session i has the same seed for every learner)."),
    workers: int | None = WORKERS,
    scheduler: str | None = SCHEDULER,
) -> None:
    """The paper's learner, plain Active-CMA-ES and the failure-structure learner in the cloth world:
    rollouts to the robot's stop rule and the final policy's success rate, paired by seed."""
    from knitcap.checks import check_int
    from knitcap.studies.cloth.learners import parse_learners, run_learners

    nworkers = _check(workers, scheduler, seed, out)
    names = parse_learners(learners)
    check_int("--sessions", sessions, 1, 100_000)
    check_int("--max-rollouts", max_rollouts, 1, 100_000)
    check_int("--trials", trials, 1, 10_000)
    params = _world_params(deterministic, param)
    _check_world(params)
    run_learners(
        out,
        names,
        sessions=sessions,
        max_rollouts=max_rollouts,
        world_params=params,
        trials=trials,
        seed=seed,
        workers=nworkers,
        scheduler=scheduler,
        echo=typer.echo,
    )
    typer.echo(f"wrote {out}/sessions.csv, summary.json, learners-cloth.md, learners-cloth.png")


def _controls(text: str) -> list[float]:
    from knitcap.cli.options import parse_floats
    from knitcap.policy.spline import validate_controls

    values = parse_floats(text, "--controls")
    validate_controls(values)
    return values


def _policies(
    policies: Path | None, controls: list[str] | None, count: int, min_success: float = 0.5
) -> list[list[float]]:
    from knitcap.checks import check_float
    from knitcap.studies.cloth.uncover import policies_from_csv

    check_float("--min-success", min_success, 0.0, 1.0)
    if controls:
        return [_controls(c) for c in controls]
    if policies is None:
        raise KnitcapError("give --policies SESSIONS.CSV (a cloth-learners study) or --controls (repeatable)")
    return policies_from_csv(policies, count, min_success=min_success)


@study_app.command("cloth-evaluate")
def evaluate_cmd(
    controls: str = typer.Option(
        ..., "--controls", help="Control points phi_1..phi_N (rad), full precision."
    ),
    trials: int = typer.Option(
        60, "--trials", help="Seeded randomised rollouts (the first 10 are the paper's)."
    ),
    param: list[str] | None = PARAM,
    uncover: str | None = typer.Option(
        None, "--uncover", help="JSON UncoverParams fields: over-pull and uncover the eyes in every trial."
    ),
    overpull: float = typer.Option(0.05, "--overpull", help="With --uncover: m past the front pole."),
    deterministic: bool = DETERMINISTIC,
    seed: int = typer.Option(0, "--seed", help="Study seed (trial j's rollout seed is drawn from it)."),
    out: Path | None = typer.Option(None, "--out", help="Directory for trials.csv and summary.json."),
    workers: int | None = WORKERS,
    scheduler: str | None = SCHEDULER,
) -> None:
    """A policy over seeded randomised trials: success and perfect rates with Wilson intervals."""
    from knitcap.checks import check_float, check_int
    from knitcap.studies.cloth.common import fmt_rate
    from knitcap.studies.cloth.evaluate import evaluate_policy

    nworkers = _check(workers, scheduler, seed, out)
    check_int("--trials", trials, 1, 100_000)
    check_float("--overpull", overpull, 0.0, 0.1)
    values = _controls(controls)
    params = _world_params(deterministic, param)
    _check_world(params)
    up = None
    if uncover is not None:
        from knitcap.worlds.cloth.uncover.params import UncoverParams

        try:
            up = json.loads(uncover) if uncover.strip() else {}
        except json.JSONDecodeError as exc:
            raise KnitcapError(f"--uncover is not JSON ({exc.msg})") from None
        if not isinstance(up, dict):
            raise KnitcapError("--uncover must be a JSON object of UncoverParams fields")
        UncoverParams().with_changes(**up)
    s = evaluate_policy(
        out,
        params,
        values,
        trials=trials,
        seed=seed,
        uncover=up,
        overpull=overpull,
        workers=nworkers,
        scheduler=scheduler,
    )
    typer.echo(f"success {fmt_rate(s['success'])}; perfect {fmt_rate(s['perfect'])}; counts {s['counts']}")
    typer.echo(f"first 10 trials: success {fmt_rate(s['first_10']['success'])}")
    if "uncover" in s:
        u = s["uncover"]
        typer.echo(
            f"uncovering: success in the {u['needed']} trials that needed it "
            f"{fmt_rate(u['success_when_needed'])}; over all trials {fmt_rate(u['success_all_trials'])}"
        )
    typer.echo(json.dumps({k: s[k] for k in ("success", "perfect", "counts")}))


@study_app.command("cloth-uncover")
def uncover_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Directory for search.csv, evaluation.csv, summary.json, the table."
    ),
    policies: Path | None = POLICIES,
    controls: list[str] | None = CONTROLS,
    count: int = COUNT,
    min_success: float = MIN_SUCCESS,
    angles: str = typer.Option("0,20,40", "--angles", help="Pull angles above the horizontal, degrees."),
    lengths: str = typer.Option("0.04,0.06,0.08", "--lengths", help="Pull lengths, m."),
    speeds: str = typer.Option("0.05,0.1,0.2", "--speeds", help="Pull speeds, m/s."),
    search_trials: int = typer.Option(
        20, "--search-trials", help="Trials of the search that need the motion (every pull each)."
    ),
    eval_trials: int = typer.Option(
        20, "--eval-trials", help="Trials after each policy that need the motion (the chosen pull)."
    ),
    attempts: int = typer.Option(
        200, "--attempts", help="At most this many candidate trials a phase (a policy in the evaluation)."
    ),
    overpull: float = typer.Option(0.05, "--overpull", help="m the cap is pulled past the front pole."),
    param: list[str] | None = PARAM,
    deterministic: bool = DETERMINISTIC,
    seed: int = typer.Option(0, "--seed", help="Study seed."),
    workers: int | None = WORKERS,
    scheduler: str | None = SCHEDULER,
) -> None:
    """§VIII: choose the eye-uncovering pull by a search, then its success rate after learned policies."""
    import math

    from knitcap.checks import check_float, check_int
    from knitcap.studies.cloth.common import parse_floats
    from knitcap.studies.cloth.uncover import pull_grid, run_uncover_study
    from knitcap.worlds.cloth.uncover.params import UncoverParams

    nworkers = _check(workers, scheduler, seed, out)
    check_int("--count", count, 1, 1000)
    check_int("--search-trials", search_trials, 1, 100_000)
    check_int("--eval-trials", eval_trials, 1, 100_000)
    check_int("--attempts", attempts, 1, 100_000)
    check_float("--overpull", overpull, 0.0, 0.1)
    pulls = pull_grid(
        [math.radians(a) for a in parse_floats(angles, "--angles")],
        parse_floats(lengths, "--lengths"),
        parse_floats(speeds, "--speeds"),
    )
    for p in pulls:
        UncoverParams().with_changes(**p)
    params = _world_params(deterministic, param)
    _check_world(params)
    pol = _policies(policies, controls, count, min_success)
    run_uncover_study(
        out,
        pol,
        params,
        pulls=pulls,
        search_trials=search_trials,
        eval_trials=eval_trials,
        attempts=attempts,
        overpull=overpull,
        seed=seed,
        workers=nworkers,
        scheduler=scheduler,
        echo=typer.echo,
    )
    typer.echo(f"wrote {out}/search.csv, evaluation.csv, summary.json, eye-uncovering-study.md")


@study_app.command("cloth-transfer")
def transfer_cmd(
    out: Path = typer.Option(..., "--out", help="Directory for trials.csv, summary.json and the table."),
    policies: Path | None = POLICIES,
    controls: list[str] | None = CONTROLS,
    count: int = COUNT,
    min_success: float = MIN_SUCCESS,
    trials: int = typer.Option(20, "--trials", help="Seeded randomised trials of each policy on each head."),
    param: list[str] | None = PARAM,
    deterministic: bool = DETERMINISTIC,
    seed: int = typer.Option(0, "--seed", help="Study seed."),
    workers: int | None = WORKERS,
    scheduler: str | None = SCHEDULER,
) -> None:
    """Learned policies on other heads (smaller, larger, the mannequin) without relearning."""
    from knitcap.checks import check_int
    from knitcap.studies.cloth.transfer import run_transfer

    nworkers = _check(workers, scheduler, seed, out)
    check_int("--count", count, 1, 1000)
    check_int("--trials", trials, 1, 100_000)
    params = _world_params(deterministic, param)
    if "head" in params or "shape" in params:
        raise KnitcapError("the transfer study chooses the heads itself; do not give --param head or shape")
    _check_world(params)
    pol = _policies(policies, controls, count, min_success)
    run_transfer(
        out, pol, params, trials=trials, seed=seed, workers=nworkers, scheduler=scheduler, echo=typer.echo
    )
    typer.echo(f"wrote {out}/trials.csv, summary.json, cloth-transfer.md")


@study_app.command("cloth-perception")
def perception_cmd(
    out: Path = typer.Option(..., "--out", help="File for the error model (JSON)."),
    trials: int = typer.Option(10, "--trials", help="Rendered placements of the mannequin."),
    seed: int = typer.Option(0, "--seed", help="Seed of the placements and the sensor noise."),
) -> None:
    """The §III pipeline's error on rendered clouds: the cloth world's perceived-head model."""
    from knitcap.checks import check_int, check_seed
    from knitcap.fileio import Format, output_target, write_json_atomic
    from knitcap.studies.cloth.perception import perception_errors

    output_target(out, formats=(Format("json", (".json",)),), option="--out", stdout=False)
    check_seed("--seed", seed)
    check_int("--trials", trials, 2, 1000)
    res = perception_errors(trials=trials, seed=seed)
    write_json_atomic(res, out)
    typer.echo(json.dumps({"mean": res["mean"], "sd": res["sd"]}))
    typer.echo(f"wrote {out}")
