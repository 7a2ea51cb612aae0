"""The learners study on the project's toy: interleaved, resumable from its CSV, independent of the
number of workers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from knitcap.studies.learner_runs import summarize
from knitcap.studies.learners import Setting, load_study, markdown_table, plan, run_study

SETTINGS = [
    Setting("t", "paper", 0.0, label="no delay", sessions=4),
    Setting("t", "failure", 0.0, label="no delay", sessions=4),
    Setting("t", "none", None, label="toy delay", sessions=2),
]


def test_plan_interleaves_settings() -> None:
    tasks = plan(SETTINGS, 4, 1, 2)
    first = [t.setting.learner for t in tasks[:3]]
    assert sorted(first) == ["failure", "none", "paper"]
    assert sum(len(t.seeds) for t in tasks) == 10


def test_run_is_resumable_and_worker_independent(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    partial = run_study(SETTINGS[:1], 4, chunk=2, csv_path=path, progress=False)
    full = run_study(SETTINGS, 4, chunk=2, csv_path=path, progress=False)  # continues, reruns nothing
    assert full.rollouts[SETTINGS[0].key] == partial.rollouts[SETTINGS[0].key]
    assert len(path.read_text().splitlines()) == 1 + 10
    again = run_study(SETTINGS, 4, chunk=3, workers=2, progress=False)
    for st in SETTINGS:
        assert np.array_equal(again.rollouts[st.key], full.rollouts[st.key], equal_nan=True)
    loaded = load_study(path, SETTINGS)
    for k in full.rollouts:
        assert np.array_equal(loaded.rollouts[k], full.rollouts[k], equal_nan=True)
    assert "failure-structure learner" in markdown_table(loaded)


def test_summary_counts_unsolved_as_never_solved() -> None:
    s = summarize([100.0, 200.0, math.nan, math.nan])
    assert s["solved_150"] == 0.25 and s["solved_300"] == 0.5
    assert s["median"] is None
    assert summarize([60.0, 80.0, math.nan])["median"] == 80.0
    lo, hi = s["ci_300"]
    assert lo < 0.5 < hi
