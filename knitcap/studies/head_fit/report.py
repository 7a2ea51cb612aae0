"""Tables, figures and files of the population study: against the targets of issue 14, per sensor.

Targets (a face within +-25 degrees): median ratio <= 1.15 and worst <= 1.3 (ratio: the true
upper-head RMSD of the fit over the best oblate spheroid's for that head); nose tip <= 10 mm;
heading <= 5 degrees; no face refused; every head turned 90-180 degrees away refused. Rates come
with Wilson 95 % intervals (scipy).
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.fileio import write_bytes_atomic, write_json_atomic
from knitcap.studies.head_fit.population import (
    CAMERA_DISTANCE_M,
    CAMERA_DISTANCE_RANGE_M,
    CAMERA_ELEVATION_DEG,
    CAMERA_ELEVATION_RANGE_DEG,
)
from knitcap.studies.head_fit.trials import NOSE_SEEN_READINGS

TARGETS = {"median_ratio": 1.15, "worst_ratio": 1.3, "nose_mm": 10.0, "heading_deg": 5.0}
#: A fit whose tilt is off by more than this (deg) is counted (no target in issue 14; the paper
#: reports the SD of alpha, 0.95 deg, and a cap pulled 10 degrees off the head's crown is a visible
#: error).
TILT_FLAG_DEG = 10.0
FACE_RANGE_DEG = 25.0


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of k successes in n trials."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def sensor_summary(rows: list[dict[str, Any]], sensor: str) -> dict[str, Any]:
    """The figures against the targets for one sensor."""
    mine = [r for r in rows if r["sensor"] == sensor]
    faces = [r for r in mine if not r["away"] and abs(r["yaw_deg"]) <= FACE_RANGE_DEG]
    fitted = [r for r in faces if not r["refused"]]
    away = [r for r in mine if r["away"]]
    ratio = np.array([r["ratio"] for r in fitted])
    nose = np.array([r["nose_error_mm"] for r in fitted])
    seen = np.array([r.get("nose_readings", NOSE_SEEN_READINGS) >= NOSE_SEEN_READINGS for r in fitted], bool)
    head = np.array([r["heading_error_deg"] for r in fitted])
    # the fits warned that the nose may be in a hole (a run without the column: none), and how many
    # of those, and of the others, are wrong (nose or heading beyond its target)
    warned = np.array([bool(r.get("nose_hidden", False)) for r in fitted], bool)
    wrong = (nose > TARGETS["nose_mm"]) | (head > TARGETS["heading_deg"])
    refused_faces = len(faces) - len(fitted)
    away_refused = sum(r["refused"] for r in away)
    # the tilt (alpha) against the head's up; a run without the column has none
    tilted = [r for r in fitted if "tilt_error_deg" in r]
    tilt = np.array([r["tilt_error_deg"] for r in tilted], float)
    tilt_sd = tilt_sd_per_head(tilted)

    def q(x: np.ndarray, p: float) -> float:
        return float(np.percentile(x, p)) if len(x) else math.nan

    out = {
        "sensor": sensor,
        "faces": len(faces),
        "fitted": len(fitted),
        "median_ratio": q(ratio, 50),
        "p90_ratio": q(ratio, 90),
        "worst_ratio": float(ratio.max()) if len(ratio) else math.nan,
        "median_nose_mm": q(nose, 50),
        "max_nose_mm": float(nose.max()) if len(nose) else math.nan,
        "nose_over_10mm": int(np.sum(nose > TARGETS["nose_mm"])),
        # the same over the fits whose nose the sensor saw (trials.NOSE_SEEN_READINGS readings or
        # more near the true tip; a run without the column counts every fit as seen)
        "fitted_nose_seen": int(np.sum(seen)),
        "max_nose_mm_seen": float(nose[seen].max()) if np.any(seen) else math.nan,
        "nose_over_10mm_seen": int(np.sum(nose[seen] > TARGETS["nose_mm"])),
        "median_nose_offset_mm": {  # per component, in the head's frame (x right, y forward, z up)
            k: q(np.array([r[f"nose_error_{k}_mm"] for r in fitted if f"nose_error_{k}_mm" in r]), 50)
            for k in ("lateral", "forward", "up")
        },
        "median_heading_deg": q(head, 50),
        "max_heading_deg": float(head.max()) if len(head) else math.nan,
        "heading_over_5deg": int(np.sum(head > TARGETS["heading_deg"])),
        "median_tilt_deg": q(tilt, 50),
        "median_abs_tilt_deg": q(np.abs(tilt), 50),
        "p95_abs_tilt_deg": q(np.abs(tilt), 95),
        "max_abs_tilt_deg": float(np.abs(tilt).max()) if len(tilt) else math.nan,
        "tilt_over_10deg": int(np.sum(np.abs(tilt) > TILT_FLAG_DEG)),
        # the paper's repeatability (§VII-A: SD of alpha 0.95 deg over one head's ten placements),
        # per head: the median and the largest over the heads
        "tilt_sd_per_head_median_deg": q(tilt_sd, 50),
        "tilt_sd_per_head_max_deg": float(tilt_sd.max()) if len(tilt_sd) else math.nan,
        "nose_hidden_warned": int(np.sum(warned)),
        "nose_hidden_warned_wrong": int(np.sum(warned & wrong)),
        "wrong_not_warned": int(np.sum(~warned & wrong)),
        "faces_refused": refused_faces,
        "faces_refused_ci": wilson(refused_faces, len(faces)),
        "away": len(away),
        "away_refused": int(away_refused),
        "away_refused_ci": wilson(int(away_refused), len(away)),
        "median_rmsd_true_mm": q(np.array([r["rmsd_true_mm"] for r in fitted]), 50),
        "cpu_s_median": q(np.array([r["cpu_s"] for r in fitted]), 50),
    }
    fit_ok = len(fitted) > 0  # without fits there is nothing to judge (None: not measured)
    out["meets"] = {
        "median_ratio": out["median_ratio"] <= TARGETS["median_ratio"] if fit_ok else None,
        "worst_ratio": out["worst_ratio"] <= TARGETS["worst_ratio"] if fit_ok else None,
        "nose": out["max_nose_mm"] <= TARGETS["nose_mm"] if fit_ok else None,
        "heading": out["max_heading_deg"] <= TARGETS["heading_deg"] if fit_ok else None,
        "no_face_refused": refused_faces == 0,
        "every_away_refused": away_refused == len(away),
    }
    return out


def tilt_sd_per_head(rows: list[dict[str, Any]]) -> np.ndarray:
    """The standard deviation (ddof = 1) of ``tilt_error_deg`` over each head's rows (one sensor's
    fits), for the heads with two fits or more: the paper's repeatability of alpha, per head."""
    by: dict[str, list[float]] = {}
    for r in rows:
        by.setdefault(r["subject"], []).append(float(r["tilt_error_deg"]))
    return np.array([_sample_sd(v) for v in by.values() if len(v) >= 2], float)


def _budget(settings: dict[str, Any]) -> str:
    """The refinement's budget of a run's settings, in words (runs before ``max_generations``:
    a fixed count)."""
    g, most = settings["generations"], settings.get("max_generations")
    if most is None or most <= g:
        return f"{g} generations"
    return f"{g} generations, then on until converged up to {most}"


def _sample_sd(values: list[float]) -> float:
    """The sample standard deviation (ddof = 1); NaN for fewer than two values."""
    return float(np.std(values, ddof=1)) if len(values) >= 2 else math.nan


def per_head_table(rows: list[dict[str, Any]], subjects: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per head and sensor."""
    out = []
    for s in subjects:
        for sensor in sorted({r["sensor"] for r in rows}):
            mine = [r for r in rows if r["subject"] == s["name"] and r["sensor"] == sensor]
            faces = [r for r in mine if not r["away"]]
            fit = [r for r in faces if not r["refused"]]
            ratio = [r["ratio"] for r in fit]
            tilt_fit = [r for r in fit if "tilt_error_deg" in r]
            out.append(
                {
                    "head": s["name"],
                    "kind": s["kind"],
                    "sensor": sensor,
                    "best_rmsd_mm": s["best_rmsd_mm"],
                    "true_rmsd_mm_median": float(np.median([r["rmsd_true_mm"] for r in fit]))
                    if fit
                    else math.nan,
                    "ratio_median": float(np.median(ratio)) if fit else math.nan,
                    "ratio_max": float(np.max(ratio)) if fit else math.nan,
                    "nose_mm_max": float(np.max([r["nose_error_mm"] for r in fit])) if fit else math.nan,
                    "heading_deg_max": float(np.max([r["heading_error_deg"] for r in fit]))
                    if fit
                    else math.nan,
                    "tilt_deg_median": float(np.median([r["tilt_error_deg"] for r in tilt_fit]))
                    if tilt_fit
                    else math.nan,
                    "tilt_deg_sd": _sample_sd([r["tilt_error_deg"] for r in tilt_fit]),
                    "faces_refused": len(faces) - len(fit),
                    "faces": len(faces),
                    "away_refused": sum(r["refused"] for r in mine if r["away"]),
                    "away": sum(r["away"] for r in mine),
                }
            )
    return out


def reliability(rows: list[dict[str, Any]], bins: int = 5) -> dict[str, Any]:
    """Calibration of the face confidence on the population of ``rows``: per confidence bin, the mean
    confidence and the observed rate of right faces (nose <= 15 mm and heading <= 10 degrees)."""
    fit = [r for r in rows if not r["refused"] and not r["away"]]
    if not fit:
        return {"bins": [], "brier": math.nan, "n": 0}
    conf = np.array([r["confidence"] for r in fit])
    right = np.array([r["nose_error_mm"] <= 15.0 and r["heading_error_deg"] <= 10.0 for r in fit], float)
    edges = np.linspace(0.0, 1.0, bins + 1)
    out = []
    for lo, hi in itertools.pairwise(edges):
        sel = (conf >= lo) & ((conf < hi) | (hi == 1.0))
        if np.any(sel):
            out.append(
                {
                    "lo": lo,
                    "hi": hi,
                    "n": int(sel.sum()),
                    "mean_confidence": float(conf[sel].mean()),
                    "right_rate": float(right[sel].mean()),
                }
            )
    return {"bins": out, "brier": float(np.mean((conf - right) ** 2)), "n": len(fit)}


def _csv(rows: list[dict[str, Any]]) -> bytes:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in keys})
    return buf.getvalue().encode()


def _signed(x: float | None, nd: int = 1) -> str:
    """``x`` with its sign (``-`` for None or NaN)."""
    return "-" if x is None or not math.isfinite(x) else f"{x:+.{nd}f}"


def _fmt(x: float, nd: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def markdown(
    summaries: list[dict[str, Any]], heads: list[dict[str, Any]], rel: dict[str, Any], result: dict[str, Any]
) -> str:
    """The study's Markdown: targets per sensor, refusals, calibration, per-head table."""
    yes = {True: "yes", False: "**no**", None: "(none)"}
    st = result["settings"]
    mach = result["machine"]
    n_heads = len(result["subjects"])
    kinds = {k: sum(1 for x in result["subjects"] if x["kind"] == k) for k in ("mannequin", "scan")}
    intro = [
        f"Command: `{result['command']}`",
        "",
        f"Population `{st['population']}` (seed {st['seed']}): {n_heads} heads "
        f"({kinds['mannequin']} procedural, {kinds['scan']} scan deformations) x {st['placements']} face "
        f"placements (|yaw| <= 25 deg, +-10 cm) and {st['away']} turned away (90-180 deg) x sensors "
        f"{', '.join(st['sensors'])}; {st['frames']} frame(s) per fit; {_budget(st)}; "
        f"fit options {st['fit_options']}.",
        "",
        (
            "Camera: each placement its own, {:g}-{:g} m from the table's centre and {:g}-{:g} deg "
            "above it.".format(*CAMERA_DISTANCE_RANGE_M, *CAMERA_ELEVATION_RANGE_DEG)
            if st.get("camera_spread")
            else f"Camera: the paper's set-up, {CAMERA_DISTANCE_M:g} m from the table's centre and "
            f"{CAMERA_ELEVATION_DEG:g} deg above it."
        ),
        "",
        f"Machine: {mach['cpus']} CPUs, Python {mach['python']}, {mach['platform']}; load average at the end "
        f"{', '.join(f'{x:.1f}' for x in mach['load_average'])} (shared with other jobs). Wall time "
        f"{result['wall_s']:.0f} s with {st['workers']} worker(s); CPU time {result['cpu_s']:.0f} s.",
        "",
    ]

    def row(cells: list[Any]) -> str:
        return "| " + " | ".join(str(c) for c in cells) + " |"

    head1 = [
        "sensor",
        "median ratio (<= 1.15)",
        "worst ratio (<= 1.3)",
        "max nose mm (<= 10)",
        "max heading deg (<= 5)",
        "faces refused (0)",
        "turned away refused (all)",
    ]
    lines = [*intro, row(head1), row(["---"] * len(head1))]
    for s in summaries:
        m = s["meets"]
        lo, hi = s["away_refused_ci"]
        flo, fhi = s["faces_refused_ci"]
        lines.append(
            row(
                [
                    s["sensor"],
                    f"{_fmt(s['median_ratio'], 3)} {yes[m['median_ratio']]}",
                    f"{_fmt(s['worst_ratio'], 3)} {yes[m['worst_ratio']]}",
                    f"{_fmt(s['max_nose_mm'], 1)} {yes[m['nose']]}",
                    f"{_fmt(s['max_heading_deg'], 1)} {yes[m['heading']]}",
                    f"{s['faces_refused']}/{s['faces']} (95 % CI {_fmt(flo, 3)}-{_fmt(fhi, 3)}) "
                    + yes[m["no_face_refused"]],
                    f"{s['away_refused']}/{s['away']} (95 % CI {_fmt(lo, 3)}-{_fmt(hi, 3)}) "
                    + yes[m["every_away_refused"]],
                ]
            )
        )
    head2 = [
        "sensor",
        "p90 ratio",
        "median nose mm",
        "median nose offset mm (right / forward / up)",
        "faces with nose > 10 mm",
        "the same, nose in the data (max mm)",
        "median heading deg",
        "faces with heading > 5 deg",
        "tilt deg: median, median / max of its size",
        "faces with tilt > 10 deg",
        "tilt SD per head deg: median / max (paper 0.95)",
        "median true RMSD mm",
        "median fit CPU s",
        "warned: nose may be hidden (wrong among them)",
    ]
    lines += ["", row(head2), row(["---"] * len(head2))]
    for s in summaries:
        lines.append(
            row(
                [
                    s["sensor"],
                    _fmt(s["p90_ratio"], 3),
                    _fmt(s["median_nose_mm"], 1),
                    " / ".join(
                        "-" if v is None or not math.isfinite(v) else f"{v:+.1f}"
                        for v in s.get("median_nose_offset_mm", {}).values()
                    )
                    or "-",
                    f"{s['nose_over_10mm']}/{s['fitted']}",
                    f"{s['nose_over_10mm_seen']}/{s['fitted_nose_seen']} ({_fmt(s['max_nose_mm_seen'], 1)})",
                    _fmt(s["median_heading_deg"], 1),
                    f"{s['heading_over_5deg']}/{s['fitted']}",
                    f"{_signed(s.get('median_tilt_deg'))}, {_fmt(s.get('median_abs_tilt_deg', math.nan), 1)}"
                    f" / {_fmt(s.get('max_abs_tilt_deg', math.nan), 1)}",
                    f"{s.get('tilt_over_10deg', 0)}/{s['fitted']}",
                    f"{_fmt(s.get('tilt_sd_per_head_median_deg', math.nan), 1)}"
                    f" / {_fmt(s.get('tilt_sd_per_head_max_deg', math.nan), 1)}",
                    _fmt(s["median_rmsd_true_mm"]),
                    _fmt(s["cpu_s_median"]),
                    f"{s.get('nose_hidden_warned', 0)}/{s['fitted']} "
                    f"({s.get('nose_hidden_warned_wrong', 0)})",
                ]
            )
        )
    if st.get("camera_spread"):
        lines += ["", *camera_table(result["rows"], list(st["sensors"]))]
    reasons: dict[str, int] = {}
    for r in result["rows"]:
        if r["refused"]:
            key = ("turned away " if r["away"] else "face ") + r["reason"].split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    lines += [
        "",
        "Refusals by placement kind and message:",
        "",
        "| placement, message | count |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v} |" for k, v in sorted(reasons.items())]
    lines += [
        "",
        f"Face confidence on the {st['population']} population (accepted faces, n = {rel['n']}, Brier score "
        f"{_fmt(rel['brier'], 3)}):",
        "",
        "| confidence bin | n | mean confidence | right-face rate |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {b['lo']:.1f}-{b['hi']:.1f} | {b['n']} | {b['mean_confidence']:.3f} | {b['right_rate']:.3f} |"
        for b in rel["bins"]
    ]
    head3 = [
        "head",
        "kind",
        "sensor",
        "best spheroid RMSD mm",
        "true RMSD mm",
        "ratio median",
        "ratio max",
        "nose max mm",
        "heading max deg",
        "tilt median deg (SD)",
        "faces refused",
        "away refused",
    ]
    lines += [
        "",
        "Per head (medians and maxima over its face placements):",
        "",
        row(head3),
        row(["---"] * len(head3)),
    ]
    for h in heads:
        lines.append(
            row(
                [
                    h["head"],
                    h["kind"],
                    h["sensor"],
                    _fmt(h["best_rmsd_mm"]),
                    _fmt(h["true_rmsd_mm_median"]),
                    _fmt(h["ratio_median"], 3),
                    _fmt(h["ratio_max"], 3),
                    _fmt(h["nose_mm_max"], 1),
                    _fmt(h["heading_deg_max"], 1),
                    f"{_signed(h.get('tilt_deg_median'))} ({_fmt(h.get('tilt_deg_sd', math.nan), 1)})",
                    f"{h['faces_refused']}/{h['faces']}",
                    f"{h['away_refused']}/{h['away']}",
                ]
            )
        )
    return "\n".join(lines) + "\n"


#: The ratio figure's axis ends here on every sensor; larger ratios go in its last bar.
RATIO_AXIS_MAX = 2.2


def plot_ratio_distribution(rows: list[dict[str, Any]], path: Path) -> None:
    """Histogram of the ratio per sensor, the targets marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sensors = sorted({r["sensor"] for r in rows})
    fig, axes = plt.subplots(
        1, len(sensors), figsize=(4.2 * len(sensors), 3.2), sharex=True, sharey=True, squeeze=False
    )
    # one scale for every sensor; fits beyond RATIO_AXIS_MAX are counted in the last bar and named
    edges = np.arange(0.9, RATIO_AXIS_MAX + 0.025 + 1e-9, 0.025)
    for ax, s in zip(axes[0], sensors, strict=True):
        x = np.array([r["ratio"] for r in rows if r["sensor"] == s and not r["refused"] and not r["away"]])
        ax.hist(np.minimum(x, edges[-1] - 0.0125), bins=edges, color="tab:blue")
        over = x[x > RATIO_AXIS_MAX]
        if len(over):
            ax.annotate(
                f"{len(over)} above {RATIO_AXIS_MAX:g}\n(max {over.max():.2f}) in the last bar",
                xy=(edges[-1] - 0.0125, 1),
                xytext=(0.97, 0.45),
                textcoords="axes fraction",
                ha="right",
                fontsize=7,
                arrowprops={"arrowstyle": "->", "lw": 0.6},
            )
        ax.axvline(1.15, color="tab:orange", ls="--", label="median target 1.15")
        ax.axvline(1.3, color="tab:red", ls="--", label="worst target 1.3")
        if len(x):
            ax.axvline(float(np.median(x)), color="k", label=f"median {np.median(x):.3f}")
        ax.set_title(s)
        ax.set_xlabel("true upper-head RMSD / best spheroid's")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("fits")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), path)


#: The camera's elevation (degrees) and distance (m) bins of :func:`camera_table`.
ELEVATION_BINS_DEG = ((30.0, 40.0), (40.0, 50.0), (50.0, 60.0))
DISTANCE_BINS_M = ((0.7, 0.9), (0.9, 1.1), (1.1, 1.3))


def camera_table(rows: list[dict[str, Any]], sensors: list[str]) -> list[str]:
    """Markdown lines: the targets' figures per sensor and camera bin (elevation, then distance) of a
    run whose placements each had their own camera (``--camera-spread``). A bin holds (lo, hi], the
    first one [lo, hi], so that every value of the ranges falls into exactly one bin."""
    head = [
        "sensor",
        "camera",
        "faces",
        "median ratio",
        "p90 ratio",
        "worst ratio",
        "nose > 10 mm",
        "heading > 5 deg",
        "faces refused",
        "turned away refused",
        "median tilt deg",
        "tilt > 10 deg",
    ]
    out = [
        "By the camera's elevation and distance (each placement drew its own camera):",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    bins = [("elevation", lo, hi, "deg", k == 0) for k, (lo, hi) in enumerate(ELEVATION_BINS_DEG)]
    bins += [("distance", lo, hi, "m", k == 0) for k, (lo, hi) in enumerate(DISTANCE_BINS_M)]
    for sensor in sensors:
        for kind, lo, hi, unit, first in bins:
            key = "camera_elevation_deg" if kind == "elevation" else "camera_distance_m"
            sel = [
                r
                for r in rows
                if r["sensor"] == sensor
                and key in r
                and (lo < r[key] or (first and lo == r[key]))
                and r[key] <= hi
            ]
            faces = [r for r in sel if not r["away"]]
            fitted = [r for r in faces if not r["refused"]]
            away = [r for r in sel if r["away"]]
            ratio = np.array([r["ratio"] for r in fitted], float)
            tilt = np.array([r["tilt_error_deg"] for r in fitted if "tilt_error_deg" in r], float)
            cells = [
                sensor,
                f"{kind} {lo:g}-{hi:g} {unit}",
                str(len(faces)),
                _fmt(float(np.median(ratio)), 3) if len(ratio) else "-",
                _fmt(float(np.percentile(ratio, 90)), 3) if len(ratio) else "-",
                _fmt(float(np.max(ratio)), 3) if len(ratio) else "-",
                f"{sum(r['nose_error_mm'] > 10 for r in fitted)}/{len(fitted)}",
                f"{sum(r['heading_error_deg'] > 5 for r in fitted)}/{len(fitted)}",
                f"{sum(bool(r['refused']) for r in faces)}/{len(faces)}",
                f"{sum(bool(r['refused']) for r in away)}/{len(away)}",
                _signed(float(np.median(tilt))) if len(tilt) else "-",
                f"{int(np.sum(np.abs(tilt) > TILT_FLAG_DEG))}/{len(tilt)}",
            ]
            out.append("| " + " | ".join(cells) + " |")
    return out


def write_population_report(result: dict[str, Any], out: Path) -> tuple[list[Path], str]:
    """Write trials CSV, per-head CSV, summary JSON, Markdown and the ratio figure to ``out``."""
    out = Path(out)
    rows = result["rows"]
    sensors = list(result["settings"]["sensors"])
    summaries = [sensor_summary(rows, s) for s in sensors]
    heads = per_head_table(rows, result["subjects"])
    rel = reliability(rows)
    text = markdown(summaries, heads, rel, result)
    files = [
        out / "population-trials.csv",
        out / "population-heads.csv",
        out / "population-summary.json",
        out / "population.md",
        out / "population-ratio.png",
    ]
    write_bytes_atomic(_csv(rows), files[0])
    write_bytes_atomic(_csv(heads), files[1])
    summary = {k: v for k, v in result.items() if k != "rows"}
    summary.update(
        schema="knitcap.study.head-fit-population/1", targets=TARGETS, per_sensor=summaries, reliability=rel
    )
    write_json_atomic(_clean(summary), files[2])
    write_bytes_atomic(text.encode(), files[3])
    plot_ratio_distribution(rows, files[4])
    return files, text


def _clean(x: Any) -> Any:
    """JSON-safe: NaN to None, tuples to lists, NumPy scalars to Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
