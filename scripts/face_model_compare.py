"""Face models decided on the same calibration candidates, per sensor: how a model fitted on one
camera set-up does on another (docs/results/head-fit-population.md, "The camera spread").

    .venv/bin/python scripts/face_model_compare.py CANDIDATES.csv MODEL.json [MODEL.json ...] \
        [--skip-mannequins 60 --skip-scans 10]

``CANDIDATES.csv``: the ``face-candidates.csv`` of ``knitcap study head-fit --calibrate`` (with
or without ``--camera-spread``). ``MODEL.json``: a face model (``face_model.json`` of such a run;
the word ``installed`` for the packaged one). ``--skip-mannequins`` / ``--skip-scans`` leave out
the tuning stream's first procedural heads and scan deformations (numeric order), the ones a model
was fitted on, so that the rest is a holdout. Each frame is decided as ``find_face`` decides it
(``calibrate.decide_frames``); printed per model and sensor: faces refused, faces given a wrong
candidate, turned-away heads accepted, of how many.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from face_model_holdout import _rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("candidates")
    ap.add_argument("models", nargs="+", help="face_model.json files, or 'installed'")
    ap.add_argument("--skip-mannequins", type=int, default=0)
    ap.add_argument("--skip-scans", type=int, default=0)
    args = ap.parse_args()

    import json

    from knitcap.head.face import FaceModel, default_face_model
    from knitcap.studies.head_fit.calibrate import decide_frames

    rows = _rows(args.candidates)

    def number(name: str) -> int:
        return int(name[2:])

    def kept(name: str) -> bool:
        skip = args.skip_mannequins if name[1] == "m" else args.skip_scans
        return number(name) >= skip

    rows = [r for r in rows if kept(r["subject"])]
    if not rows:
        sys.exit("no candidates left after --skip-mannequins / --skip-scans")
    heads = len({r["subject"] for r in rows})
    print(f"{args.candidates}: {heads} heads, {len(rows)} candidates")
    sensors = sorted({r["sensor"] for r in rows})
    for path in args.models:
        model = (
            default_face_model()
            if path == "installed"
            else FaceModel.from_dict(json.loads(Path(path).read_text()))
        )
        cells = []
        total = decide_frames(model, rows)
        for s in sensors:
            d = decide_frames(model, [r for r in rows if r["sensor"] == s])
            cells.append(
                f"{s} {d['faces_refused']}/{d['faces']} {d['faces_wrong']} {d['away_accepted']}/{d['away']}"
            )
        print(
            f"{path}: threshold {model.min_confidence:.3f}; refused / wrong / away accepted: "
            f"all {total['faces_refused']}/{total['faces']} {total['faces_wrong']} "
            f"{total['away_accepted']}/{total['away']}; " + "; ".join(cells)
        )


if __name__ == "__main__":
    main()
