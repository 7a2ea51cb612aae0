"""One frame's face candidates as the face model scores them: why a face was refused or a wrong
candidate chosen (docs/results/head-fit-population.md, "Tried after 07a96c2 and not kept").

    .venv/bin/python scripts/face_candidates_of_frame.py HEAD SENSOR PLACEMENT [--seed 0] \
        [--population report] [--camera-spread] [--model face_model.json]

``HEAD`` is a head's name in the population (e.g. rs08: scan deformation 8; rm04: procedural head
4), ``PLACEMENT`` its placement's index (0-9 face placements, then the turned-away ones), as in a
``population-trials.csv`` row of ``knitcap study head-fit --population`` with the same ``--seed``
and ``--camera-spread``. Printed per candidate: whether it is right (the study's label), its nose
error, its cues' z-scores (the model's standardisation, after its clip), its logit and its
confidence, and the frame's decision (``calibrate.decide_frames``) against the model's threshold.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("head")
    ap.add_argument("sensor")
    ap.add_argument("placement", type=int)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--population", choices=("report", "tuning"), default="report")
    ap.add_argument("--camera-spread", action="store_true")
    ap.add_argument("--model", help="a face_model.json (default: the packaged one)")
    args = ap.parse_args()

    from knitcap.errors import KnitcapError
    from knitcap.head.face import CUES, FaceModel, default_face_model
    from knitcap.studies.head_fit import default_scan_path
    from knitcap.studies.head_fit.calibrate import decide_frames
    from knitcap.studies.head_fit.population import SENSORS, placements
    from knitcap.studies.head_fit.study import PopulationSettings, specs_of
    from knitcap.studies.head_fit.subjects import build_subject
    from knitcap.studies.head_fit.trials import face_candidate_rows

    if args.sensor not in SENSORS:
        sys.exit(f"sensor must be one of {', '.join(SENSORS)}, got {args.sensor!r}")
    try:
        model = (
            default_face_model()
            if args.model is None
            else FaceModel.from_dict(json.loads(Path(args.model).read_text()))
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        sys.exit(f"{args.model}: not a face model ({type(exc).__name__}: {exc})")
    scan = default_scan_path()
    settings = PopulationSettings(
        population=args.population, seed=args.seed, scan_path=str(scan) if scan.is_file() else None
    )
    specs = specs_of(settings)
    index = next((i for i, s in enumerate(specs) if s.name == args.head), None)
    if index is None:
        sys.exit(
            f"no head {args.head!r} in the {args.population} population ({specs[0].name}-{specs[-1].name})"
        )
    pls = placements(
        index, settings.placements, settings.away, args.seed, args.population, args.camera_spread
    )
    if not 0 <= args.placement < len(pls):
        sys.exit(f"placement must lie in 0-{len(pls) - 1}, got {args.placement}")
    try:
        subject = build_subject(specs[index], settings.scan_path, seed=index)
        rows = face_candidate_rows(subject, pls[args.placement], args.sensor)
    except KnitcapError as exc:
        sys.exit(f"{args.head} {args.sensor} placement {args.placement}: {exc}")
    if not rows:
        print("no face candidates (no mirror-symmetric axis with a nose)")
        return
    import numpy as np

    x = np.array([[r[c] for c in CUES] for r in rows], float)
    xc = x if model.clip_low is None else np.clip(x, model.clip_low, model.clip_high)
    z = (xc - model.mean) / model.scale
    logit = model.logit(x)
    conf = model.confidence(logit)
    print(f"{args.head} {args.sensor} placement {args.placement} (seed {args.seed}): yaw "
          f"{rows[0]['yaw_deg']:+.1f} deg, {'turned away' if rows[0]['away'] else 'face'}; "
          f"threshold {model.min_confidence:.3f}")  # fmt: skip
    print("  k right nose_mm " + " ".join(f"{c:>10}" for c in CUES) + "   logit   conf")
    for k, r in enumerate(rows):
        print(f"{k:3d} {'yes' if r['right'] else ' no':>5} {r['nose_error_mm']:7.1f} "
              + " ".join(f"{v:+10.2f}" for v in z[k]) + f" {logit[k]:+7.2f} {conf[k]:6.3f}")  # fmt: skip
    print("decided:", decide_frames(model, rows))


if __name__ == "__main__":
    main()
