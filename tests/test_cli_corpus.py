"""The CLI corpus (issue 12): for every command, the bad inputs of tests/cli_corpus_tables.py,
each run in its own process against the installed typer, must end with exit code 2, exactly one
``knitcap: error:`` line, no traceback, byte-identical input files and no file created, quickly
(a wall timeout and a CPU limit per case: a hung case fails). Known failures of commands owned by
others are strict xfails (tests/cli_corpus_known.py): fixing one makes its row fail until it is
unmarked. ``python scripts/cli_corpus_table.py`` prints the per-command table."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from cli_corpus_harness import Result, run_cases
from cli_corpus_known import KNOWN_FAILURES
from cli_corpus_tables import all_cases, command_paths

CASES = all_cases()
BY_ID = {c.id: c for c in CASES}


def _param(case_id: str) -> object:
    owner = KNOWN_FAILURES.get(case_id)
    marks = [pytest.mark.xfail(strict=True, reason=f"owner: {owner}")] if owner else []
    return pytest.param(case_id, id=case_id, marks=marks)


@pytest.fixture(scope="module")
def corpus(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Result]:
    """Run, once and in parallel, the cases whose tests were selected."""
    wanted = [
        item.callspec.params["case_id"]
        for item in request.session.items
        if item.module is request.module and hasattr(item, "callspec") and "case_id" in item.callspec.params
    ]
    jobs = max(2, min(4, (os.cpu_count() or 2) + 1))
    return run_cases([BY_ID[i] for i in wanted], tmp_path_factory.mktemp("corpus"), jobs=jobs)


@pytest.mark.parametrize("case_id", [_param(c.id) for c in CASES])
def test_bad_input(corpus: dict[str, Result], case_id: str) -> None:
    result = corpus[case_id]
    assert not result.problems(), result.summary()


def test_the_corpus_covers_every_command_with_300_cases_or_more() -> None:
    commands = set(command_paths())
    covered = {c.command for c in CASES}
    assert commands <= covered, f"commands without bad inputs: {sorted(commands - covered)}"
    assert len(CASES) >= 300
    for command in commands:
        assert sum(c.command == command for c in CASES) >= 10, command


def test_known_failures_are_real_cases() -> None:
    assert set(KNOWN_FAILURES) <= set(BY_ID), sorted(set(KNOWN_FAILURES) - set(BY_ID))
    own = {
        "sessions list",
        "sessions show",
        "sessions export",
        "plot session",
        "knitcap",
        "sessions",
        "study",
        "plot",
    }
    assert not [i for i in KNOWN_FAILURES if BY_ID[i].command in own], (
        "rows of the corpus owner's commands must pass"
    )


def test_the_verdict_catches_every_kind_of_failure(tmp_path: Path) -> None:
    """The harness itself: a success, a traceback, two lines, a parser error for a checked value, a
    modified input, a created file, a hang and a busy case are all failures; a clean error is not."""
    from cli_corpus_harness import Case

    ok = "knitcap: error: --seed must be an integer in [0, 4294967295], got -1\n"
    case = Case("t", "x", ("x",), needle="seed")

    def problems(**kw: object) -> str:
        fields = {"case": case, "rc": 2, "stdout": "", "stderr": ok, "wall": 0.1, "cpu": 0.1, **kw}
        return "; ".join(Result(**fields).problems())  # type: ignore[arg-type]

    assert problems() == ""
    assert "exit code 1" in problems(rc=1)
    assert "traceback" in problems(stderr="Traceback (most recent call last):\n" + ok)
    assert "2 'knitcap: error:' lines" in problems(stderr=ok + ok)
    assert "internal error" in problems(stderr="knitcap: error: internal error: ValueError: x\n")
    assert "renamed flag" in problems(stderr="knitcap: error: learn: No such option: --seed\n")
    assert "does not mention 'seed'" in problems(stderr="knitcap: error: bad\n")
    assert "inputs modified: in.txt" in problems(modified=["in.txt"])
    assert "files created: out.csv" in problems(created=["out.csv"])
    assert "hung" in problems(timed_out=True) and "CPU" in problems(busy=True)

    fx = tmp_path / "fx"
    fx.mkdir()
    cases = [
        Case("t", "success", ("--help",)),
        Case(
            "t",
            "a hang",
            ("console", "--db", "c.sqlite", "--sim-world", "toy", "--port", "{port}"),
            setup=("freeport",),
            timeout=4,
        ),
        Case(
            "t",
            "busy",
            ("study", "hyperparams", "--panel", "a", "--sessions", "500", "--out", "hp"),
            cpu_limit=0.3,
        ),
        Case("t", "clean", ("sessions", "list", "--db", "none.sqlite")),
    ]
    res = run_cases(cases, tmp_path / "run", jobs=2, fixtures=fx)
    assert "exit code 0, not 2" in "; ".join(res["t: success"].problems())
    assert res["t: a hang"].timed_out and res["t: busy"].busy
    assert res["t: clean"].problems() == [], res["t: clean"].summary()
