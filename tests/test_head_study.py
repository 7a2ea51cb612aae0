"""The head-fit study (paper §VII-A): its table and files agree with its own per-trial records, and its
ground-truth helpers agree with independent computations."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.studies.head_fit import fit_best_spheroid, run_head_fit_study, upper_head_vertices


def test_small_study_writes_consistent_files(tmp_path):
    study = run_head_fit_study(tmp_path, trials=2, generations=4, max_generations=None, seed=3)
    names = [
        "head-fit-trials.csv",
        "head-fit-rmsd-per-generation.csv",
        "head-fit-summary.json",
        "head-fit.md",
    ]
    names += ["fig7-rmsd-per-generation.png", "fig4-mannequin.png", "fig2-mannequin.png"]
    for name in names:
        assert (tmp_path / name).stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "head-fit-trials.csv").open()))
    assert len(rows) == 2
    summary = json.loads((tmp_path / "head-fit-summary.json").read_text())["summaries"][0]
    vis = np.array([float(r["rmsd_visible_mm"]) for r in rows])
    assert summary["rmsd_visible_mm"][0] == pytest.approx(vis.mean())
    assert summary["rmsd_visible_mm"][1] == pytest.approx(vis.std(ddof=1))
    b = np.array([float(r["b_mm"]) for r in rows])
    row = next(line for line in study.markdown_table().splitlines() if line.startswith("| SD of b = c, mm"))
    assert row.split("|")[2].strip() == f"{b.std(ddof=1):.2f}"
    per_gen = list(csv.DictReader((tmp_path / "head-fit-rmsd-per-generation.csv").open()))
    assert len(per_gen) == 5  # generations 0..4
    assert float(per_gen[-1]["mannequin_mean_mm"]) == pytest.approx(vis.mean(), rel=0.2)


def test_fig7_carries_a_converged_run_s_best_to_the_longest(tmp_path):
    """Runs that go on until converged stop at different generations; the per-generation table runs
    to the longest, each shorter run's best so far standing after its stop."""
    study = run_head_fit_study(tmp_path, trials=3, generations=2, max_generations=400, seed=5)
    runs = [t.generations_run for t in study.trials]
    assert all(2 <= r < 400 for r in runs) and len(set(runs)) > 1  # they converged, at different times
    assert [len(t.history_mm) for t in study.trials] == [r + 1 for r in runs]
    per_gen = list(csv.DictReader((tmp_path / "head-fit-rmsd-per-generation.csv").open()))
    assert len(per_gen) == max(runs) + 1
    for g in (0, min(runs), max(runs)):
        want = [t.history_mm[min(g, len(t.history_mm) - 1)] for t in study.trials]
        assert float(per_gen[g]["mannequin_mean_mm"]) == pytest.approx(np.mean(want), abs=1e-4)
    rows = list(csv.DictReader((tmp_path / "head-fit-trials.csv").open()))
    assert [int(r["generations_run"]) for r in rows] == runs
    assert all(r["converged"] == "True" for r in rows)


def test_study_needs_two_trials(tmp_path):
    with pytest.raises(KnitcapError):
        run_head_fit_study(tmp_path, trials=1)


def test_best_spheroid_recovers_an_exact_spheroid():
    truth = Ellipsoid.from_angles([0.01, -0.02, 0.005], 0.0, 0.0, 0.2, [0.07, 0.095, 0.095])
    rng = np.random.default_rng(0)
    pts = truth.surface_points(rng.uniform(0, np.pi / 2, 1500), rng.uniform(0, 2 * np.pi, 1500))
    start = Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.1, 0.1])
    best, rmsd = fit_best_spheroid(pts, start)
    assert rmsd < 1e-6
    assert np.allclose(best.semi_axes, truth.semi_axes, atol=1e-6)


def test_upper_head_cut_is_a_quarter_of_the_way_from_nose_to_top():
    pts = np.column_stack([np.zeros(101), np.zeros(101), np.linspace(-0.1, 0.1, 101)])
    upper = upper_head_vertices(pts, np.array([0.0, 0.1, -0.06]))
    assert upper[:, 2].min() > -0.06 + 0.16 / 4 - 1e-12
    assert upper[:, 2].min() < -0.06 + 0.16 / 4 + 0.002 + 1e-12
