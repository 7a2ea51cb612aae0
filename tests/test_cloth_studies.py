"""The cloth studies: the same rows for any number of workers (local processes and a Dask
LocalCluster on 127.0.0.1), resuming after an interruption, the summaries, and bad options."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from knitcap.studies.cloth import outcome_map as om
from knitcap.studies.cloth.learners import parse_learners, run_learners, summarise
from knitcap.studies.cloth.uncover import pull_grid, run_uncover_study

#: two constant paths that slip early (cheap rollouts), two trials each
PHIS = (0.3, 0.35)
#: the robot's variability, one cap size (so that each worker builds one model, not seven)
CONFIGS = [om.MapConfig("default", {"variability": {"cap_size": None}})]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("cpu_s")  # the only column that depends on the machine
    return sorted(rows, key=lambda r: (r["config"], float(r["phi"]), int(r["trial"])))


def _map(out: Path, **kw) -> dict:
    return om.run_map(out, CONFIGS, phis=PHIS, trials=2, seed=3, chunk=1, progress=False, **kw)


def test_the_map_is_the_same_for_any_number_of_workers_and_on_dask(tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    one = _map(tmp_path / "one", workers=1)
    _map(tmp_path / "two", workers=2)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        _map(tmp_path / "dask", scheduler=cluster.scheduler_address)
    want = _rows(tmp_path / "one" / "rows.csv")
    assert len(want) == 4 and all(r["outcome"] == "slip" for r in want)
    assert _rows(tmp_path / "two" / "rows.csv") == want
    assert _rows(tmp_path / "dask" / "rows.csv") == want
    assert one["configs"][0]["cells"][0]["slip"]["k"] == 2
    # an interrupted map (the last row lost, the one before torn by the kill) resumes to the same rows
    path = tmp_path / "one" / "rows.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-2]) + lines[-2][:7])
    _map(tmp_path / "one", workers=1)
    assert _rows(path) == want


def test_compare_maps_checks_band_edges_and_intervals() -> None:
    def cfg(label: str, ks: list[int]) -> dict:
        from knitcap.studies import stats

        cells = [
            {"phi": p, "success": stats.rate([i < k for i in range(20)])}
            for p, k in zip((0.5, 0.55, 0.6), ks, strict=True)
        ]
        band = [c["phi"] for c in cells if c["success"]["rate"] >= 0.5]
        return {"label": label, "cells": cells, "band": [min(band), max(band)], "median_cpu_s": 1.0}

    summary = {"phis": [0.5, 0.55, 0.6], "configs": [cfg("a", [2, 12, 18]), cfg("b", [3, 9, 19])]}
    res = om.compare_maps(summary, "a", "b")
    assert res["edges_within_one_step"] and res["phis_with_disjoint_intervals"] == []
    summary["configs"].append(cfg("c", [18, 19, 20]))
    res = om.compare_maps(summary, "a", "c")
    assert res["phis_with_disjoint_intervals"] == [0.5] and res["edges_within_one_step"]


def test_a_learners_study_of_one_session_and_its_summary(tmp_path: Path) -> None:
    summary = run_learners(
        tmp_path, ["paper", "none"], sessions=1, max_rollouts=9, world_params={"variability": "none"},
        trials=1, seed=0, progress=False,
    )  # fmt: skip
    with open(tmp_path / "sessions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["learner"] for r in rows} == {"paper", "none"} and all(r["rollouts"] == "9" for r in rows)
    assert rows[0]["seed"] == rows[1]["seed"]  # paired
    assert len(json.loads(rows[0]["final_controls"])) == 6
    assert summary["learners"]["paper"]["sessions"] == 1 and (tmp_path / "learners-cloth.png").exists()
    with pytest.raises(Exception, match="other settings"):
        run_learners(tmp_path, ["paper"], sessions=1, max_rollouts=18, world_params={"variability": "none"},
                     trials=1, progress=False)  # fmt: skip


def test_learners_summary_counts_unsolved_sessions_as_never() -> None:
    def row(learner: str, s: int, rollouts: int, reached: bool, k: int) -> dict[str, str]:
        return {
            "learner": learner, "session": str(s), "rollouts": str(rollouts),
            "reached_stop_rule": "1" if reached else "0",
            "successes": str(k), "perfects": "0", "trials": "20", "success_rate": str(k / 20),
            "successes_first_generation": "1", "cpu_s": "1.0",
        }  # fmt: skip

    rows = [row("paper", i, 18 + 9 * i, True, 15) for i in range(6)] + [
        row("none", i, 72, False, 5) for i in range(6)
    ]
    s = summarise(rows, ["paper", "none"], 72)
    assert s["learners"]["none"]["rollouts_median"] == float("inf")
    assert s["learners"]["paper"]["final_success_pooled"]["k"] == 90
    t = s["paired_tests"][0]
    assert t["reached_sign_test"]["a_only"] == 6 and t["reached_sign_test"]["p_value"] < 0.05
    assert parse_learners("paper,failure-structure") == ["paper", "failure-structure"]


def test_the_uncovering_study_chooses_the_best_pull(tmp_path: Path) -> None:
    import math

    pulls = pull_grid([math.radians(20)], [0.01, 0.06], [0.1])
    s = run_uncover_study(
        tmp_path, [[0.75] * 6], {"variability": "none"}, pulls=pulls, search_trials=1, eval_trials=1,
        overpull=0.05, progress=False,
    )  # fmt: skip
    grid = {g["length"]: g["success"]["k"] for g in s["grid"]}
    assert grid == {0.01: 0, 0.06: 1}  # 1 cm leaves the eyes covered, 6 cm uncovers them
    assert s["chosen"]["length"] == 0.06 and s["pooled"]["success"]["k"] == 1
    assert s["search_candidates"]["needed"]["k"] == 1 and s["pooled"]["covered_before_mean"] > 0.5


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "knitcap", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["cloth-learners", "--learners", "paper,magic"], "--learners"),
        (["cloth-learners", "--scheduler", "http://x"], "--scheduler"),
        (["cloth-learners", "--sessions", "0"], "--sessions"),
        (["cloth-outcome-map", "--param", "timestep=0.5"], "too coarse"),
        (["cloth-outcome-map", "--phis", "0.5,x"], "--phis"),
        (["cloth-outcome-map", "--config", "a={"], "not JSON"),
        (["cloth-evaluate", "--controls", "0.7,0.7,3,0.7"], "outside"),
        (["cloth-uncover", "--controls", "0.7,0.7,0.7,0.7", "--lengths", "0.5"], "length"),
        (["cloth-transfer", "--policies", "missing.csv"], "cannot read"),
    ],
)
def test_bad_options_are_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    r = _cli("study", *args[:1], "--out", str(tmp_path / "o"), *args[1:])
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr
