"""The face model's variants cross-validated by head on one calibration run's candidates: the
saturation of the monotone cues, the L2 penalty, linear against quadratic
(docs/results/head-fit-population.md, "Tried after 07a96c2 and not kept: the monotone cues
saturated").

    knitcap study head-fit --calibrate --camera-spread --mannequins 60 --scans 10 --placements 6 \
        --away 3 --workers 2 --out RUN
    .venv/bin/python scripts/face_model_cv.py RUN/face-candidates.csv [--folds 2] \
        [--saturation 0.5,0.75,0.9,0.975] [--l2 1,10] [--repeats R]

Each variant is fitted on the heads of all folds but one and decides the frames of the one left out
(``calibrate.cross_validate``, heads dealt to folds in sorted order); printed per variant: faces
(|yaw| <= 25 degrees) refused, faces given a wrong candidate, turned-away heads accepted, of how
many, and the threshold of the variant fitted on every head. The first line is the installed
settings (``calibrate.FACE_L2``, ``SATURATION_QUANTILE``, quadratic). ``--repeats R``: besides
that split, R random ones (``cross_validate(seed=0..R-1)``), each variant's faces refused per split
as the mean and range, and its paired difference from the installed settings on the same split
(mean, and on how many splits it refused fewer / more).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from face_model_holdout import _rows


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("candidates")
    ap.add_argument("--folds", type=int, default=2)
    ap.add_argument("--saturation", type=_floats, default=[0.5, 0.75, 0.9, 0.975])
    ap.add_argument("--l2", type=_floats, default=[1.0, 10.0])
    ap.add_argument("--repeats", type=int, default=0, help="random head splits besides the sorted one")
    args = ap.parse_args()

    if args.repeats < 0:
        sys.exit(f"--repeats must be 0 or more, got {args.repeats}")
    if args.folds < 2:
        sys.exit(f"--folds must be at least 2, got {args.folds}")
    if not all(0.0 < q < 1.0 for q in args.saturation) or not all(v > 0.0 for v in args.l2):
        sys.exit("--saturation quantiles must lie in (0, 1) and --l2 penalties be positive")
    if not Path(args.candidates).is_file():
        sys.exit(f"{args.candidates}: no such file (the face-candidates.csv of a --calibrate run)")

    from knitcap.head.face import CUES

    try:
        rows = _rows(args.candidates)
    except (KeyError, ValueError, TypeError) as exc:
        sys.exit(f"{args.candidates}: not a face-candidates.csv ({type(exc).__name__}: {exc})")
    except OSError as exc:
        sys.exit(f"{args.candidates}: cannot be read ({exc.strerror or exc})")
    need = ("subject", "sensor", "placement", "away", "right", "yaw_deg", "paper_ncc", *CUES)
    missing = sorted({k for r in rows for k in need if k not in r})
    if not rows or missing:
        what = f"its columns lack {', '.join(missing)}" if missing else "it has no candidates"
        sys.exit(f"{args.candidates}: not a face-candidates.csv ({what})")
    if len({r["subject"] for r in rows}) < args.folds:
        sys.exit(f"{args.candidates}: fewer heads than --folds {args.folds}")
    try:
        _report(args, rows)
    except ValueError as exc:  # e.g. a fold with no right candidates to saturate on
        sys.exit(f"{args.candidates}: {exc}")


def _report(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    from knitcap.studies.head_fit import calibrate

    variants: list[tuple[str, dict[str, Any]]] = [("installed settings", {})]
    variants += [(f"saturation {q:g}", {"saturation_quantile": q}) for q in args.saturation]
    variants += [(f"l2 {v:g}", {"l2": v}) for v in args.l2]
    variants += [("linear", {"quadratic": False})]
    print(f"{args.candidates}: {len({r['subject'] for r in rows})} heads, {len(rows)} candidates")
    for name, kw in variants:
        cv = calibrate.cross_validate(rows, folds=args.folds, **kw)
        model = calibrate.fit_face_model(rows, **kw)
        print(
            f"{name:>20}: faces refused {cv['faces_refused']}/{cv['faces']}, wrong {cv['faces_wrong']}, "
            f"turned away accepted {cv['away_accepted']}/{cv['away']}; threshold {model.min_confidence:.3f}",
            flush=True,
        )
    if args.repeats:
        print(f"{args.repeats} random splits into {args.folds} folds (seeds 0-{args.repeats - 1}):")
        base: list[int] = []
        for name, kw in variants:
            runs = [
                calibrate.cross_validate(rows, folds=args.folds, seed=s, **kw) for s in range(args.repeats)
            ]
            refused = [cv["faces_refused"] for cv in runs]
            base = base or refused
            diff = [a - b for a, b in zip(refused, base, strict=True)]

            def mean(key: str, runs: list[dict[str, int]] = runs) -> float:
                return sum(cv[key] for cv in runs) / len(runs)

            print(
                f"{name:>20}: faces refused mean {mean('faces_refused'):.1f} "
                f"(range {min(refused)}-{max(refused)}), wrong {mean('faces_wrong'):.1f}, turned away "
                f"accepted {mean('away_accepted'):.1f}; refused against the installed settings "
                f"{sum(diff) / len(diff):+.1f}, fewer on {sum(d < 0 for d in diff)} splits, "
                f"more on {sum(d > 0 for d in diff)}",
                flush=True,
            )


if __name__ == "__main__":
    main()
