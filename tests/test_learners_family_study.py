"""The toy-family learner study (issue 16) in small: one CSV row a session, paired seeds, resumable,
independent of the number of workers; the report's tables, targets and figures; the command's
errors."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.studies.learners_family import COLUMNS, run_family_study, session_seed
from knitcap.studies.learners_family_report import BINS, TARGETS, load_rows, paired, report, write_report

WORLDS = [0, 1, 2]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("family")
    n = run_family_study("tuning", WORLDS, 2, ["paper", "failure"], out, progress=False)
    assert n == 12
    return out


def test_one_row_a_session_with_the_world_and_paired_seeds(study: Path) -> None:
    rows = _rows(study / "sessions.csv")
    assert len(rows) == 12 and tuple(rows[0]) == COLUMNS
    by = {(r["learner"], int(r["world"]), int(r["session"])): r for r in rows}
    for w in WORLDS:
        for i in range(2):
            a, b = by[("paper", w, i)], by[("failure", w, i)]
            assert int(a["seed"]) == int(b["seed"]) == session_seed(1, w, i)
            assert a["sigma_delay"] == b["sigma_delay"] and a["half_width"] == b["half_width"]
            for r in (a, b):
                assert (r["rollouts_to_solve"] == "") == (r["solved"] == "0")
                assert 9 <= int(r["rollouts"]) <= 300
    # what the study is for: the failure-structure learner (its defaults) solves these sessions
    # within 150 real rollouts, and never later than the paper's method on the same seed
    for w in WORLDS:
        for i in range(2):
            mine, ref = by[("failure", w, i)], by[("paper", w, i)]
            assert mine["solved"] == "1" and int(mine["rollouts"]) <= 150
            assert ref["solved"] == "0" or int(mine["rollouts"]) <= int(ref["rollouts"])
    from knitcap.worlds.toy_family import draw_geometry

    m = draw_geometry("tuning", 1)
    r = by[("paper", 1, 0)]
    assert float(r["sigma_delay"]) == m.geometry.sigma_delay and float(r["label_noise"]) == m.label_noise


def test_resumable_and_independent_of_workers(study: Path, tmp_path: Path) -> None:
    assert run_family_study("tuning", WORLDS, 2, ["paper", "failure"], study, progress=False) == 0
    other = tmp_path / "two"
    run_family_study("tuning", WORLDS[:1], 2, ["paper", "failure"], other, progress=False)
    assert run_family_study("tuning", WORLDS, 2, ["paper", "failure"], other, workers=2, progress=False) == 8

    def key(r: dict[str, str]) -> tuple:
        return (r["learner"], r["world"], r["session"], r["seed"], r["rollouts_to_solve"])

    assert sorted(map(key, _rows(other / "sessions.csv"))) == sorted(map(key, _rows(study / "sessions.csv")))
    # a torn last line (a kill while writing) is dropped and that task runs again
    text = (other / "sessions.csv").read_text()
    (other / "sessions.csv").write_text(text[: text.rstrip("\n").rfind("\n") + 1] + "tuning,2,dr")
    assert run_family_study("tuning", WORLDS, 2, ["paper", "failure"], other, progress=False) == 1
    assert sorted(map(key, _rows(other / "sessions.csv"))) == sorted(map(key, _rows(study / "sessions.csv")))


def test_report_tables_targets_and_figures(study: Path, tmp_path: Path) -> None:
    rows = load_rows(study, "tuning")
    text, data = report(rows)
    assert "### Targets (issue 16)" in text and "Paired with the paper's method" in text
    for title in ("feedback delay", "label noise", "tube half-width", "slack", "second failure mode"):
        assert f"By {title}" in text
    s = data["conditions"]["drawn"]["summary"]
    paper = next(d for d in s if d["learner"] == "paper" and d["title"] == "all")
    solved = [r["to_solve"] for r in rows if r["learner"] == "paper"]
    assert paper["sessions"] == 6 and paper["solved_300"] == pytest.approx(np.mean(~np.isnan(solved)))
    binned = sum(d["sessions"] for d in data["conditions"]["drawn"]["bins"]["sigma_delay"])
    assert binned == 12  # every session falls in one delay bin
    p = paired(rows, "failure")
    assert p is not None and p["faster"] + p["slower"] + p["ties"] == 6
    assert {t.name for t in TARGETS} >= {c["target"] for c in data["targets"]}
    paths = write_report(study, "tuning", tmp_path / "fig")
    assert all(x.exists() and x.stat().st_size > 0 for x in paths)
    assert json.loads((study / "summary-tuning.json").read_text())["family"] == "tuning"
    assert {b.column for bins in BINS.values() for b in bins} <= set(COLUMNS)


def test_bins_cover_the_family_ranges() -> None:
    for col, edges in (
        ("sigma_delay", (0.0, math.pi / 4)),
        ("label_noise", (0.0, 0.1)),
        ("half_width", (0.08, 0.16)),
    ):
        bins = BINS[col]
        assert bins[0].lo == edges[0] and bins[-1].hi == pytest.approx(edges[1])
        for v in np.linspace(*edges, 9):
            assert sum(b({col: v}) for b in bins) == 1


def test_bad_input_fails_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(KnitcapError, match="family must be one of"):
        run_family_study("training", WORLDS, 1, ["paper"], tmp_path, progress=False)
    with pytest.raises(KnitcapError, match="unknown learner"):
        run_family_study("tuning", WORLDS, 1, ["kNN"], tmp_path, progress=False)
    with pytest.raises(KnitcapError, match="does not take"):
        run_family_study("tuning", WORLDS, 1, ["failure"], tmp_path, params={"k": 3}, progress=False)
    assert not (tmp_path / "sessions.csv").exists()


ERRORS = [
    (["--family", "train"], "--family must be one of tuning, held-out"),
    (["--worlds", "0"], "--worlds must be an integer in [1, 1000000]"),
    (["--sigma-delay", "pi/zero"], "--sigma-delay must be an angle"),
    (["--label-noise", "2"], "--label-noise must lie in [0, 1]"),
    (["--set", "failure_pool=1"], "--set failure_pool must be an integer in"),
    (["--set", "window=0.3"], "--set: unknown parameter 'window'"),
    (["--scheduler", "localhost:8786"], "--scheduler must be a Dask address"),
    (["--report-only"], "sessions.csv does not exist"),
]


@pytest.mark.parametrize(("args", "message"), ERRORS)
def test_cli_errors_are_one_line(tmp_path: Path, args: list[str], message: str, capsys) -> None:
    from knitcap.cli import main

    assert main(["study", "learners", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / "o" / "sessions.csv").exists()


def test_cli_errors_in_a_subprocess(tmp_path: Path) -> None:
    """The installed command: exit 2, one line, no traceback."""
    for args, message in (ERRORS[0], ERRORS[4]):
        cmd = [sys.executable, "-m", "knitcap", "study", "learners", "--out", str(tmp_path / "o"), *args]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr
