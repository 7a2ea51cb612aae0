"""Tables, targets and figures of the toy-family learner study, made from its sessions CSV.

* **Summary** per condition and learner: sessions solved within 150 and 300 real rollouts (Wilson
  95 % intervals) and the median rollouts to solve (unsolved sessions count as never solved; the
  95 % order-statistic interval, :func:`~knitcap.studies.stats.median_interval`).
* **Bins** of every world parameter (:data:`BINS`: delay, label noise, half-width, slack,
  second failure mode, number of shapes), the same columns per bin and learner.
* **Paired with the paper's method** (same world, same session seed): sessions each learner
  solved faster, the exact sign test on "solved within 150/300", the signed-rank test on the
  rollouts to solve (unsolved at budget + 1), and the worlds where a learner was *worse* than the
  paper's method: it solved fewer of the world's sessions within the budget, or its median
  rollouts to solve (unsolved = never) is higher.
* **Targets** of issue 16 (:data:`TARGETS`), each met or not with its numbers.

Figures: the solved fraction against real rollouts per learner (all worlds; the low-delay,
low-noise region; the rest; each override condition), the median against the delay and the
label noise per learner, and the first :data:`GALLERY` worlds of the study (their band, ceiling
and deepest 6-point path).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic
from knitcap.studies.learner_runs import BUDGET, json_ready, median_text, pct, summarize
from knitcap.studies.learners_family import SESSIONS_CSV, results_table

PI = math.pi
Row = dict[str, Any]


def load_rows(out: Path, family: str | None = None) -> list[Row]:
    """The sessions of ``out/sessions.csv`` with typed values (only ``family``'s if given)."""
    table = results_table(out)
    if not table.path.exists():
        raise KnitcapError(f"{table.path} does not exist: run the study first")
    rows = []
    for r in table.rows():
        if family is not None and r["family"] != family:
            continue
        rows.append(
            {
                **r,
                "world": int(r["world"]),
                "session": int(r["session"]),
                "seed": int(r["seed"]),
                "solved": r["solved"] == "1",
                "rollouts": int(r["rollouts"]),
                "to_solve": math.nan if r["rollouts_to_solve"] == "" else float(r["rollouts_to_solve"]),
                "half_width": float(r["half_width"]),
                "sigma_delay": float(r["sigma_delay"]),
                "label_noise": float(r["label_noise"]),
                "second_mode": r["second_mode"] == "1",
                "slack": float(r["slack"]),
                "shapes": int(r["shapes"]),
            }
        )
    return rows


def learner_key(r: Row) -> str:
    """A row's learner with its parameters (``failure[{...}]`` when it has some)."""
    return r["learner"] if not r["params"] else f"{r['learner']}[{r['params']}]"


@dataclass(frozen=True)
class Bin:
    """A bin of one world parameter: rows with ``lo <= value < hi`` (``<= hi`` for the last)."""

    column: str
    label: str
    lo: float
    hi: float
    last: bool = False

    def __call__(self, r: Row) -> bool:
        v = float(r[self.column])
        return self.lo <= v < self.hi or (self.last and v == self.hi)


def _bins(column: str, edges: Sequence[float], names: Sequence[str]) -> list[Bin]:
    return [
        Bin(column, names[i], edges[i], edges[i + 1], last=i == len(edges) - 2) for i in range(len(edges) - 1)
    ]


BINS: dict[str, list[Bin]] = {
    "sigma_delay": _bins(
        "sigma_delay",
        [0, PI / 16, PI / 8, 3 * PI / 16, PI / 4],
        ["0–π/16", "π/16–π/8", "π/8–3π/16", "3π/16–π/4"],
    ),
    "label_noise": _bins(
        "label_noise", [0, 0.025, 0.05, 0.075, 0.1], ["0–2.5 %", "2.5–5 %", "5–7.5 %", "7.5–10 %"]
    ),
    "half_width": _bins(
        "half_width", [0.08, 0.10, 0.12, 0.14, 0.16], ["0.08–0.10", "0.10–0.12", "0.12–0.14", "0.14–0.16"]
    ),
    "slack": _bins(
        "slack", [0.03, 0.06, 0.09, 0.12, 0.16], ["0.03–0.06", "0.06–0.09", "0.09–0.12", "0.12–0.16"]
    ),
    "second_mode": [
        Bin("second_mode", "no ceiling", 0, 0.5),
        Bin("second_mode", "ceiling", 0.5, 1, last=True),
    ],
    "shapes": [
        Bin("shapes", f"{k} shape{'s' if k > 1 else ''}", k, k + 1, last=k == 4) for k in (1, 2, 3, 4)
    ],
}
BIN_TITLES = {
    "sigma_delay": "feedback delay σ_delay (rad)",
    "label_noise": "label noise",
    "half_width": "tube half-width h (rad)",
    "slack": "slack of the best 6-point path (rad)",
    "second_mode": "second failure mode",
    "shapes": "shapes in the centre line",
}


def region_a(r: Row) -> bool:
    """Delay up to pi/8 and label noise up to 5 % (the first target's region)."""
    return r["sigma_delay"] <= PI / 8 + 1e-12 and r["label_noise"] <= 0.05 + 1e-12


@dataclass(frozen=True)
class Target:
    """One target of issue 16: in ``condition`` (``drawn`` or an override) on the rows ``where``
    selects, the share solved within ``within`` rollouts is at least ``share`` (and the median at
    most ``median`` when given)."""

    name: str
    condition: str
    where: Callable[[Row], bool]
    within: int
    share: float
    median: float | None = None


TARGETS = (
    Target("σ_delay ≤ π/8 and label noise ≤ 5 % (as drawn)", "drawn", region_a, 150, 0.95, 45.0),
    Target(
        "σ_delay = π/8 and label noise = 5 % (both at the limit)",
        "label_noise=0.0500,sigma_delay=0.3927",
        lambda r: True,
        150,
        0.95,
        45.0,
    ),
    Target("σ_delay = π/4 (noise as drawn)", "sigma_delay=0.7854", lambda r: True, 300, 0.80),
    Target("label noise = 10 % (delay as drawn)", "label_noise=0.1000", lambda r: True, 300, 0.80),
    Target(
        "σ_delay in [3π/16, π/4] (as drawn)", "drawn", lambda r: r["sigma_delay"] >= 3 * PI / 16, 300, 0.80
    ),
    Target(
        "label noise in [7.5 %, 10 %] (as drawn)", "drawn", lambda r: r["label_noise"] >= 0.075, 300, 0.80
    ),
)


def _by_learner(rows: Sequence[Row]) -> dict[str, list[Row]]:
    out: dict[str, list[Row]] = {}
    for r in sorted(rows, key=lambda r: (r["world"], r["session"])):
        out.setdefault(learner_key(r), []).append(r)
    return out


def _values(rows: Sequence[Row]) -> list[float]:
    return [r["to_solve"] for r in rows]


def _summary_line(title: str, learner: str, rows: Sequence[Row], budget: int) -> tuple[str, dict[str, Any]]:
    s = summarize(_values(rows), budget)
    worlds = len({r["world"] for r in rows})
    c150, c300 = s.get("ci_150", [math.nan] * 2), s.get("ci_300", [math.nan] * 2)
    mci = s["median_ci"]
    ci = f"{median_text(mci[0], budget)}–{median_text(mci[1], budget)}"
    s150 = f"{pct(s.get('solved_150', math.nan))} ({pct(c150[0])}–{pct(c150[1])})"
    s300 = f"{pct(s.get('solved_300', math.nan))} ({pct(c300[0])}–{pct(c300[1])})"
    med = f"{median_text(s['median'], budget)} ({ci})"
    line = f"| {title} | {learner} | {worlds} | {s['sessions']} | {s150} | {s300} | {med} |"
    return line, {"title": title, "learner": learner, "worlds": worlds, **s}


HEADER = (
    "| {first} | learner | worlds | sessions | solved ≤ 150 (95 % CI) | solved ≤ 300 (95 % CI) "
    "| median rollouts (95 % CI) |\n|---|---|---|---|---|---|---|"
)


def paired(
    rows: Sequence[Row], learner: str, reference: str = "paper", budget: int = BUDGET
) -> dict[str, Any] | None:
    """The paired comparison of ``learner`` with ``reference`` on the sessions both ran (module
    docstring); None when they share none."""
    from knitcap.studies.stats import paired_rank_test, paired_sign_test

    mine = {(r["world"], r["session"]): r for r in rows if learner_key(r) == learner}
    ref = {(r["world"], r["session"]): r for r in rows if learner_key(r) == reference}
    keys = sorted(set(mine) & set(ref))
    if not keys or learner == reference:
        return None
    a = np.array([mine[k]["to_solve"] for k in keys])
    b = np.array([ref[k]["to_solve"] for k in keys])
    fa, fb = np.where(np.isnan(a), np.inf, a), np.where(np.isnan(b), np.inf, b)
    worse = []
    for w in sorted({k[0] for k in keys}):
        idx = [i for i, k in enumerate(keys) if k[0] == w]
        sa, sb = int(np.sum(fa[idx] <= budget)), int(np.sum(fb[idx] <= budget))
        ma, mb = float(np.median(fa[idx])), float(np.median(fb[idx]))
        if sa < sb or ma > mb:
            worse.append({"world": w, "solved": [sa, sb], "median": [ma, mb]})
    return {
        "sessions": len(keys),
        "worlds": len({k[0] for k in keys}),
        "faster": int(np.sum(fa < fb)),
        "slower": int(np.sum(fa > fb)),
        "ties": int(np.sum(fa == fb)),
        "sign_150": paired_sign_test(fa <= 150, fb <= 150),
        "sign_300": paired_sign_test(fa <= budget, fb <= budget),
        "rank": paired_rank_test(a, b, cap=budget + 1),
        "worse_worlds": worse,
    }


def _check_target(t: Target, rows: Sequence[Row], learner: str, budget: int) -> dict[str, Any]:
    sel = [r for r in rows if r["condition"] == t.condition and learner_key(r) == learner and t.where(r)]
    if not sel:
        return {"target": t.name, "learner": learner, "sessions": 0, "met": None}
    s = summarize(_values(sel), budget)
    share = s.get(f"solved_{t.within}", math.nan) if t.within <= budget else math.nan
    met = share >= t.share and (t.median is None or (s["median"] is not None and s["median"] <= t.median))
    return {
        "target": t.name,
        "condition": t.condition,
        "learner": learner,
        "sessions": s["sessions"],
        "worlds": len({r["world"] for r in sel}),
        "within": t.within,
        "share": share,
        "share_ci": s.get(f"ci_{t.within}"),
        "needed_share": t.share,
        "median": s["median"],
        "median_ci": s["median_ci"],
        "needed_median": t.median,
        "met": bool(met),
    }


def report(rows: Sequence[Row], budget: int = BUDGET) -> tuple[str, dict[str, Any]]:
    """The Markdown report and its JSON (module docstring) of the rows of one family."""
    if not rows:
        raise KnitcapError("the sessions table has no rows for this family")
    lines: list[str] = []
    data: dict[str, Any] = {"budget": budget, "conditions": {}}
    conditions = sorted({r["condition"] for r in rows}, key=lambda c: (c != "drawn", c))
    for cond in conditions:
        crows = [r for r in rows if r["condition"] == cond]
        groups = _by_learner(crows)
        cdata: dict[str, Any] = {"summary": [], "bins": {}, "paired": {}}
        lines += [
            f"### Condition `{cond}`",
            "",
            HEADER.format(first="worlds"),
        ]
        for learner, lrows in groups.items():
            line, d = _summary_line("all", learner, lrows, budget)
            lines.append(line)
            cdata["summary"].append(d)
            if cond == "drawn":
                for title, sel in (
                    ("σ ≤ π/8, noise ≤ 5 %", region_a),
                    ("σ > π/8 or noise > 5 %", lambda r: not region_a(r)),
                ):
                    sub = [r for r in lrows if sel(r)]
                    if sub:
                        line, d = _summary_line(title, learner, sub, budget)
                        lines.append(line)
                        cdata["summary"].append(d)
        lines.append("")
        for col, bins in BINS.items():
            lines += [f"By {BIN_TITLES[col]}:", "", HEADER.format(first=BIN_TITLES[col])]
            cdata["bins"][col] = []
            for b in bins:
                for learner, lrows in groups.items():
                    sub = [r for r in lrows if b(r)]
                    if sub:
                        line, d = _summary_line(b.label, learner, sub, budget)
                        lines.append(line)
                        cdata["bins"][col].append({**d, "lo": b.lo, "hi": b.hi})
            lines.append("")
        ref = "paper" if "paper" in groups else None
        if ref is not None:
            pl = []
            for learner in groups:
                p = paired(crows, learner, ref, budget)
                if p is None:
                    continue
                cdata["paired"][learner] = p
                s150, s300, rk = p["sign_150"], p["sign_300"], p["rank"]
                cells = [
                    learner,
                    str(p["worlds"]),
                    str(p["sessions"]),
                    f"{p['faster']} / {p['ties']} / {p['slower']}",
                    f"{s150['a_only']} / {s150['b_only']} (p = {s150['p_value']:.2g})",
                    f"{s300['a_only']} / {s300['b_only']} (p = {s300['p_value']:.2g})",
                    f"{rk['median_difference']:g} (p = {rk['p_value']:.2g})",
                    str(len(p["worse_worlds"])),
                ]
                pl.append("| " + " | ".join(cells) + " |")
            if pl:
                lines += [
                    "Paired with the paper's method (same world, same session seed):",
                    "",
                    "| learner | worlds | sessions | faster / tie / slower "
                    "| solved ≤ 150 only by it / only by the paper "
                    "| solved ≤ 300 only by it / only by the paper "
                    "| median difference of rollouts (signed-rank) | worlds where it is worse |",
                    "|---|---|---|---|---|---|---|---|",
                    *pl,
                    "",
                ]
        data["conditions"][cond] = cdata
    learners = sorted({learner_key(r) for r in rows})
    checks = [
        c
        for t in TARGETS
        for learner in learners
        if (c := _check_target(t, rows, learner, budget))["sessions"]
    ]
    data["targets"] = checks
    if checks:
        tl = [
            "### Targets (issue 16)",
            "",
            "| target | learner | worlds | sessions | needed | measured | met |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in checks:
            need = f"≥ {100 * c['needed_share']:.0f} % within {c['within']}" + (
                f", median ≤ {c['needed_median']:g}" if c["needed_median"] is not None else ""
            )
            lo, hi = c["share_ci"] or [math.nan, math.nan]
            got = f"{pct(c['share'])} ({pct(lo)}–{pct(hi)}), median {median_text(c['median'], budget)}"
            met = "yes" if c["met"] else "no"
            who = f"{c['target']} | {c['learner']} | {c['worlds']} | {c['sessions']}"
            tl.append(f"| {who} | {need} | {got} | {met} |")
        lines = [*tl, "", *lines]
    return "\n".join(lines) + "\n", data


GALLERY = 18
"""How many worlds (the first of the study) the worlds figure shows."""


def write_report(out: Path, family: str, figures: Path | None = None, budget: int = BUDGET) -> list[Path]:
    """``summary-<family>.md``, ``summary-<family>.json`` and the figures from ``out/sessions.csv``."""
    from knitcap.studies.learner_plots import plot_curves, plot_medians

    rows = load_rows(out, family)
    text, data = report(rows, budget)
    data["family"] = family
    data["sessions_csv"] = str(Path(out) / SESSIONS_CSV)
    md, js = Path(out) / f"summary-{family}.md", Path(out) / f"summary-{family}.json"
    write_bytes_atomic(text.encode("utf-8"), md)
    write_bytes_atomic((json.dumps(json_ready(data), indent=1, allow_nan=False) + "\n").encode("utf-8"), js)
    fig_dir = Path(figures) if figures is not None else Path(out)
    fig_dir.mkdir(parents=True, exist_ok=True)
    curves = []
    for cond in sorted({r["condition"] for r in rows}, key=lambda c: (c != "drawn", c)):
        crows = [r for r in rows if r["condition"] == cond]
        for learner, lrows in _by_learner(crows).items():
            if cond == "drawn":
                curves.append(("all worlds (as drawn)", "", learner, _values(lrows)))
                curves.append(
                    ("σ_delay ≤ π/8, noise ≤ 5 %", "", learner, _values([r for r in lrows if region_a(r)]))
                )
                curves.append(
                    (
                        "σ_delay > π/8 or noise > 5 %",
                        "",
                        learner,
                        _values([r for r in lrows if not region_a(r)]),
                    )
                )
            else:
                curves.append(
                    (
                        cond.replace("sigma_delay", "σ_delay").replace("label_noise", "noise"),
                        "",
                        learner,
                        _values(lrows),
                    )
                )
    solved_png = fig_dir / f"learners-family-{family}-solved.png"
    plot_curves(curves, solved_png, f"toy family '{family}': sessions solved against real rollouts", budget)
    drawn = [r for r in rows if r["condition"] == "drawn"]
    paths = [md, js, solved_png]
    if drawn:
        panels = []
        for col, xlabel in (
            ("sigma_delay", "σ_delay (rad), bin centre"),
            ("label_noise", "label noise, bin centre"),
        ):
            series: dict[str, list[tuple[float, float, float, float]]] = {}
            for learner, lrows in _by_learner(drawn).items():
                pts = []
                for b in BINS[col]:
                    sub = [r for r in lrows if b(r)]
                    if sub:
                        from knitcap.studies.stats import median_interval

                        m, lo, hi = median_interval(_values(sub))
                        pts.append((0.5 * (b.lo + b.hi), m, lo, hi))
                series[learner] = pts
            panels.append((xlabel, "", series))
        median_png = fig_dir / f"learners-family-{family}-median.png"
        plot_medians(panels, median_png, f"toy family '{family}': median rollouts to solve (95 % CI)", budget)
        paths.append(median_png)
    if rows:
        from knitcap.studies.learner_plots import plot_family_gallery
        from knitcap.studies.learners_family import make_family_world

        first = sorted({int(r["world"]) for r in rows})[:GALLERY]
        gallery_png = fig_dir / f"learners-family-{family}-worlds.png"
        worlds = [make_family_world(family, w) for w in first]
        plot_family_gallery(worlds, gallery_png, f"toy family '{family}': its first {len(first)} worlds")
        paths.append(gallery_png)
    return paths
