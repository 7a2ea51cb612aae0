"""The population study (issue 14, item 2) in small: its heads' truth against independent
computations, and its tables against its own trial records."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knitcap.studies.head_fit.population import mannequin_specs, placements, scan_specs
from knitcap.studies.head_fit.report import sensor_summary, write_population_report
from knitcap.studies.head_fit.study import PopulationSettings, run_population
from knitcap.studies.head_fit.subjects import UPPER_CUT, MannequinSpec, mannequin_subject


def test_the_populations_share_no_draw_and_stay_in_their_ranges():
    tune, report = mannequin_specs(20, 0, "tuning"), mannequin_specs(20, 0, "report")
    assert not {(s.a, s.b) for s in tune} & {(s.a, s.b) for s in report}
    for s in tune + report:
        assert 0.0675 <= s.a <= 0.0825 and 0.0875 <= s.b <= 0.1075 and 0.68 <= s.a / s.b <= 0.90
        assert 0.010 <= s.nose_protrusion <= 0.030
    scans = scan_specs(9, 0, "report")
    assert sum(s.smooth == 1.0 for s in scans) == 3 and sum(s.hair == 0.0 for s in scans) >= 3
    pl = placements(0, 10, 2, 0, "report")
    assert sum(p.away for p in pl) == 2
    assert all(abs(p.yaw_deg) <= 25 for p in pl if not p.away)
    assert all(90 <= abs(p.yaw_deg) <= 180 for p in pl if p.away)
    assert placements(0, 10, 2, 0, "report") == pl  # seeded


def test_truth_of_the_default_mannequin():
    from knitcap.head.mannequin import NOSE_TIP, MannequinShape, _nose_tip_direction, _skull_radius

    protrusion = float(
        np.linalg.norm(NOSE_TIP) - _skull_radius(_nose_tip_direction()[None, :], MannequinShape())[0]
    )
    spec = MannequinSpec("m", 0.075, 0.10, 0.10, protrusion, 1.0, 0.0, 0.012, 0.0)
    subj = mannequin_subject(spec, seed=1)
    assert np.all(subj.upper[:, 2] >= subj.nose_tip[2] + UPPER_CUT)
    np.testing.assert_allclose(subj.nose_tip, [0.0, 0.112, -0.035], atol=0.002)
    # the upper skull is the ellipsoid (0.075, 0.1, 0.1): the best spheroid is near it, and its RMSD
    # is no more than that of the true ellipsoid (it is the least-squares optimum)
    np.testing.assert_allclose(subj.best.semi_axes, [0.075, 0.1, 0.1], atol=0.004)
    from knitcap.geometry.ellipsoid import Ellipsoid

    true_rmsd = np.sqrt(
        np.mean(Ellipsoid.from_angles([0, 0, 0], 0, 0, 0, [0.075, 0.1, 0.1]).signed_distance(subj.upper) ** 2)
    )
    assert subj.best_rmsd <= true_rmsd + 1e-6


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    settings = PopulationSettings(
        population="report",
        mannequins=2,
        scans=0,
        placements=1,
        away=1,
        sensors=("kinect1", "d435"),
        generations=8,
        max_generations=None,
        workers=1,
    )
    result = run_population(settings)
    out = tmp_path_factory.mktemp("pop")
    files, text = write_population_report(result, out)
    return result, out, files, text


def test_small_population_study_writes_consistent_tables(small_study):
    result, out, files, text = small_study
    for f in files:
        assert f.stat().st_size > 0
    rows = list(csv.DictReader((out / "population-trials.csv").open()))
    assert len(rows) == 2 * 2 * 2  # heads x placements x sensors
    away = [r for r in rows if r["away"] == "True"]
    assert len(away) == 4 and all(r["refused"] == "True" for r in away)
    summary = json.loads((out / "population-summary.json").read_text())
    for s in summary["per_sensor"]:
        mine = [
            r for r in rows if r["sensor"] == s["sensor"] and r["away"] == "False" and r["refused"] == "False"
        ]
        ratios = [float(r["ratio"]) for r in mine]
        assert s["median_ratio"] == pytest.approx(float(np.median(ratios)))
        assert s["max_nose_mm"] == pytest.approx(max(float(r["nose_error_mm"]) for r in mine))
    assert "| kinect1 |" in text and "| d435 |" in text
    assert all(isinstance(r["nose_readings"], int) and r["nose_readings"] >= 0 for r in result["rows"])
    fitted = [r for r in result["rows"] if not r["refused"]]
    assert fitted and all(isinstance(r["nose_hidden"], bool) for r in fitted)  # the fit's warning, recorded
    assert "warned: nose may be hidden" in text
    for r in result["rows"]:
        if not r["refused"]:
            assert r["ratio"] == pytest.approx(r["rmsd_true_mm"] / r["best_rmsd_mm"])
            parts = [r[f"nose_error_{k}_mm"] for k in ("lateral", "forward", "up")]
            assert float(np.linalg.norm(parts)) == pytest.approx(r["nose_error_mm"], rel=1e-9)
    for s in summary["per_sensor"]:
        mine = [
            r for r in result["rows"] if r["sensor"] == s["sensor"] and not r["away"] and not r["refused"]
        ]
        assert s["median_nose_offset_mm"]["up"] == pytest.approx(
            float(np.median([r["nose_error_up_mm"] for r in mine]))
        )


def test_sensor_summary_counts_refusals_with_wilson_intervals():
    rows = [
        {"sensor": "k", "away": False, "yaw_deg": 3.0, "refused": True},
        {"sensor": "k", "away": True, "yaw_deg": 120.0, "refused": True},
        {
            "sensor": "k",
            "away": False,
            "yaw_deg": 5.0,
            "refused": False,
            "ratio": 1.1,
            "nose_error_mm": 3.0,
            "heading_error_deg": 1.0,
            "rmsd_true_mm": 3.0,
            "cpu_s": 0.3,
        },
    ]
    s = sensor_summary(rows, "k")
    assert s["faces_refused"] == 1 and s["away_refused"] == 1 and not s["meets"]["no_face_refused"]
    lo, hi = s["faces_refused_ci"]
    assert 0.0 < lo < 0.5 < hi <= 1.0  # Wilson interval of 1 in 2


def test_a_scan_with_a_smoothed_face_and_hair_is_fitted(head_scan_path):
    """The failure that started issue 14: a real head with a face smoother than the template."""
    from knitcap.studies.head_fit.population import Placement
    from knitcap.studies.head_fit.subjects import ScanSpec, scan_subject
    from knitcap.studies.head_fit.trials import run_population_trial

    subj = scan_subject(ScanSpec("s", 1.0, 1.04, 0.97, 0.008, 1.0, 2), head_scan_path, seed=3)
    raw = scan_subject(ScanSpec("r", 1.0, 1.0, 1.0, 0.0, 0.0, 0), head_scan_path, seed=3)
    # 4 % longer and 8 mm of hair on the crown and the back: a longer best spheroid
    assert raw.best.b * 1.04 + 0.003 < subj.best.b < raw.best.b * 1.04 + 0.012
    rec = run_population_trial(subj, Placement(0, 12.0, 0.04, -0.03, 7, False), "kinect1")
    assert not rec["refused"], rec["reason"]
    assert rec["nose_error_mm"] < 10.0 and rec["heading_error_deg"] < 5.0
    away = run_population_trial(subj, Placement(1, 150.0, 0.0, 0.0, 8, True), "kinect1")
    assert away["refused"] and "turned away" in away["reason"]


@pytest.mark.parametrize("key", ["generations", "max_generations"])
def test_the_budget_is_the_settings_own_not_a_fit_option(key):
    """A budget in the fit options would be given twice to the fit: refused with a clear error
    before anything is rendered."""
    from knitcap.errors import KnitcapError
    from knitcap.studies.head_fit.population import Placement
    from knitcap.studies.head_fit.trials import run_population_trial

    subj = mannequin_subject(MannequinSpec("m", 0.075, 0.1, 0.1, 0.02, 0.03, 0.02, 0.0, 0.0, 0), seed=0)
    with pytest.raises(KnitcapError, match=f"budget .{key}."):
        run_population_trial(subj, Placement(0, 0.0, 0.0, 0.0, 1, False), "kinect1", fit_options={key: 5})


def test_a_cold_and_a_warm_cache_give_the_same_numbers_and_a_torn_entry_is_recomputed(tmp_path):
    import dataclasses

    settings = PopulationSettings(
        population="tuning",
        mannequins=1,
        scans=0,
        placements=1,
        away=0,
        sensors=("kinect2",),
        generations=3,
        max_generations=None,
        workers=1,
        cache_dir=str(tmp_path / "cache"),
    )
    cold = run_population(settings)
    assert cold["cache"]["hits"] == 0 and cold["cache"]["misses"] == 2  # the head and its frame
    entries = sorted((tmp_path / "cache").rglob("*.npz"))
    assert len(entries) == 2
    warm = run_population(settings)
    assert warm["cache"]["hits"] == 2 and warm["cache"]["misses"] == 0
    fresh = run_population(dataclasses.replace(settings, cache_dir=None))
    for entry in entries:  # torn as by a kill mid-write of a non-atomic writer
        entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    torn = run_population(settings)
    assert torn["cache"]["hits"] == 0 and torn["cache"]["misses"] == 2
    again = run_population(settings)
    assert again["cache"]["hits"] == 2

    def numbers(result):  # every field but the CPU time
        return [{k: v for k, v in r.items() if k != "cpu_s"} for r in result["rows"]]

    for other in (warm, fresh, torn, again):  # bit-identical records
        assert numbers(other) == numbers(cold)
        assert other["subjects"] == cold["subjects"]


def test_the_ratio_figure_draws_outliers_in_its_last_bar_and_sensors_without_fits(tmp_path):
    """One axis for every sensor: a ratio beyond RATIO_AXIS_MAX is counted in the last bar (the
    figure is drawn, no axis stretched to it), and a sensor whose faces were all refused still
    gets its panel."""
    from knitcap.studies.head_fit.report import RATIO_AXIS_MAX, plot_ratio_distribution

    rows = [{"sensor": "kinect1", "refused": False, "away": False, "ratio": r} for r in (1.05, 1.1, 1.2)]
    rows += [{"sensor": "kinect1", "refused": False, "away": False, "ratio": RATIO_AXIS_MAX + 2.0}]
    rows += [{"sensor": "d435", "refused": True, "away": False, "ratio": float("nan")}]
    path = tmp_path / "ratio.png"
    plot_ratio_distribution(rows, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_nose_readings_count_the_finite_points_within_a_centimetre_of_the_tip():
    """trials.nose_readings against a brute-force count on an organised cloud with holes (NaN)."""
    from knitcap.studies.head_fit.trials import NOSE_SEEN_RADIUS, nose_readings

    rng = np.random.default_rng(3)
    tip = np.array([0.1, -0.2, 0.9])
    cloud = tip + rng.normal(0.0, 0.012, (40, 30, 3))
    cloud[rng.random((40, 30)) < 0.3] = np.nan
    want = sum(
        1
        for p in cloud.reshape(-1, 3)
        if np.all(np.isfinite(p)) and np.sqrt(np.sum((p - tip) ** 2)) < NOSE_SEEN_RADIUS
    )
    assert 0 < want < 40 * 30
    assert nose_readings(cloud, tip) == want
    assert nose_readings(cloud.reshape(-1, 3), tip) == want
    assert nose_readings(np.full((5, 5, 3), np.nan), tip) == 0


def test_the_sensor_summary_splits_the_nose_error_by_whether_the_nose_was_in_the_data():
    """A fit whose nose lay in a hole (fewer than NOSE_SEEN_READINGS readings near the true tip)
    counts in max_nose_mm but not in max_nose_mm_seen; rows without the column count as seen."""
    from knitcap.studies.head_fit.trials import NOSE_SEEN_READINGS

    def fit(nose: float, readings: int | None) -> dict:
        r = {
            "sensor": "k", "away": False, "yaw_deg": 0.0, "refused": False, "ratio": 1.1,
            "nose_error_mm": nose, "heading_error_deg": 1.0, "rmsd_true_mm": 3.0, "cpu_s": 0.3,
        }  # fmt: skip
        if readings is not None:
            r["nose_readings"] = readings
        return r

    s = sensor_summary(
        [fit(4.0, 40), fit(12.0, NOSE_SEEN_READINGS), fit(30.0, NOSE_SEEN_READINGS - 1), fit(6.0, None)], "k"
    )
    assert s["max_nose_mm"] == 30.0 and s["nose_over_10mm"] == 2
    assert s["fitted_nose_seen"] == 3 and s["max_nose_mm_seen"] == 12.0 and s["nose_over_10mm_seen"] == 1


def test_the_sensor_summary_counts_the_fits_warned_that_the_nose_may_be_hidden():
    """Of the fits with ``nose_hidden`` (the fit's warning, knitcap.head.nose_hole), how many are
    wrong (nose > 10 mm or heading > 5 degrees), and how many wrong ones were not warned; a run
    without the column has none warned."""

    def fit(nose: float, heading: float, warned: bool | None) -> dict:
        r = {
            "sensor": "k", "away": False, "yaw_deg": 0.0, "refused": False, "ratio": 1.1,
            "nose_error_mm": nose, "heading_error_deg": heading, "rmsd_true_mm": 3.0, "cpu_s": 0.3,
        }  # fmt: skip
        if warned is not None:
            r["nose_hidden"] = warned
        return r

    rows = [fit(4.0, 1.0, True), fit(12.0, 1.0, True), fit(3.0, 7.0, False), fit(25.0, 2.0, None)]
    s = sensor_summary(rows, "k")
    assert s["nose_hidden_warned"] == 2 and s["nose_hidden_warned_wrong"] == 1 and s["wrong_not_warned"] == 2
    s = sensor_summary([fit(25.0, 2.0, None)], "k")
    assert s["nose_hidden_warned"] == 0 and s["wrong_not_warned"] == 1


def test_the_truth_s_samples_depend_on_the_surface_not_on_how_the_mesh_lists_it():
    """The same surface with its faces shuffled and each face's corners rotated (what another
    trimesh version's ``split`` returns) gives the same samples, bit for bit."""
    import trimesh

    from knitcap.studies.head_fit.subjects import area_samples

    mesh = trimesh.creation.icosphere(3, radius=0.1)
    rng = np.random.default_rng(3)
    faces = np.asarray(mesh.faces)[rng.permutation(len(mesh.faces))]
    faces = np.where(rng.uniform(size=(len(faces), 1)) < 0.5, faces[:, [1, 2, 0]], faces)
    listed_otherwise = trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False)
    np.testing.assert_array_equal(area_samples(mesh, 500, 7), area_samples(listed_otherwise, 500, 7))
    assert not np.array_equal(area_samples(mesh, 500, 7), area_samples(mesh, 500, 8))  # seeded


def test_the_truth_s_samples_are_uniform_by_area_as_trimesh_s_are():
    """On two triangles of areas 1 : 3 each gets its share (binomial, 5 sigma) and every sample lies
    in one of them; on a sphere with a bump the first two moments of the samples agree with those of
    trimesh's own sampler (a second implementation) within 5 standard errors."""
    import trimesh

    from knitcap.studies.head_fit.subjects import area_samples

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [5, 0, 0], [2, 2, 0]], float)
    two = trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [3, 4, 5]], process=False)  # areas 0.5, 3
    n = 20_000
    p = area_samples(two, n, 0)
    first = (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] + p[:, 1] <= 1 + 1e-12)
    second = (p[:, 0] >= 2 - 1e-12) & (p[:, 1] >= -1e-12) & (p[:, 1] <= (5 - p[:, 0]) * 2 / 3 + 1e-12)
    assert np.all(first | second) and np.all(p[:, 2] == 0)
    share = 0.5 / 3.5
    assert abs(first.mean() - share) < 5 * np.sqrt(share * (1 - share) / n)
    sphere = trimesh.creation.icosphere(4, radius=0.1)
    sv = np.asarray(sphere.vertices).copy()
    sv[:, 2] += 0.03 * np.exp(-((sv[:, 0] ** 2 + sv[:, 1] ** 2) / 0.002)) * (sv[:, 2] > 0)
    bumpy = trimesh.Trimesh(vertices=sv, faces=sphere.faces, process=False)
    ours = area_samples(bumpy, n, 1)
    theirs, _ = trimesh.sample.sample_surface(bumpy, n, seed=2)
    for f in (lambda x: x, lambda x: x**2):
        a, b = f(ours), f(np.asarray(theirs))
        se = np.sqrt(a.var(axis=0) / n + b.var(axis=0) / n)
        assert np.all(np.abs(a.mean(axis=0) - b.mean(axis=0)) < 5 * se)


@settings(max_examples=60, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    alpha=st.floats(-0.7, 0.7),
    t=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_the_tilt_error_is_alpha_of_a_head_standing_upright(yaw, alpha, t):
    """The fitted up axis of a head turned by ``yaw`` about the vertical and tilted by ``alpha``
    about its left-right axis (the face up for alpha > 0: w = Rz(yaw) Rx(alpha) e_z, written out
    here) gives a tilt error of alpha, wherever the head stands."""
    from knitcap.studies.head_fit.subjects import tilt_error_deg

    cz, sz, ca, sa = math.cos(yaw), math.sin(yaw), math.cos(alpha), math.sin(alpha)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    w = rz @ np.array([0.0, -sa, ca])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rz, t
    assert tilt_error_deg(w, pose) == pytest.approx(math.degrees(alpha), abs=1e-9)
    # the fitted frame of knitcap.head.tilt (the pipeline's) for the same head: the same angle
    from knitcap.head.tilt import tilt_frame

    assert tilt_error_deg(tilt_frame([cz, sz, 0.0], alpha)[:, 2], pose) == pytest.approx(
        math.degrees(alpha), abs=1e-9
    )


def test_the_sensor_summary_reports_the_tilt_and_its_spread_per_head():
    """Signed and absolute medians, the largest, the count beyond 10 degrees, and the paper's
    repeatability (the SD over a head's placements, ddof = 1) per head, against hand counts; rows
    without the column (runs before it) count for nothing."""

    def fit(subject: str, tilt: float | None) -> dict:
        r = {
            "sensor": "k", "subject": subject, "away": False, "yaw_deg": 0.0, "refused": False,
            "ratio": 1.1, "nose_error_mm": 2.0, "heading_error_deg": 1.0, "rmsd_true_mm": 3.0,
            "cpu_s": 0.3,
        }  # fmt: skip
        if tilt is not None:
            r["tilt_error_deg"] = tilt
        return r

    rows = [fit("h1", 1.0), fit("h1", 3.0), fit("h2", -2.0), fit("h2", 12.0), fit("h3", 5.0), fit("h4", None)]
    s = sensor_summary(rows, "k")
    assert s["median_tilt_deg"] == pytest.approx(3.0)  # of 1, 3, -2, 12, 5
    assert s["median_abs_tilt_deg"] == pytest.approx(3.0)  # of 1, 3, 2, 12, 5
    assert s["max_abs_tilt_deg"] == 12.0 and s["tilt_over_10deg"] == 1
    sd1, sd2 = math.sqrt(2.0), math.sqrt(98.0)  # h3 has one fit: no spread
    assert s["tilt_sd_per_head_median_deg"] == pytest.approx((sd1 + sd2) / 2)
    assert s["tilt_sd_per_head_max_deg"] == pytest.approx(sd2)
    none = sensor_summary([fit("h4", None)], "k")
    assert math.isnan(none["median_tilt_deg"]) and none["tilt_over_10deg"] == 0
