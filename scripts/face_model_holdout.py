"""The face model judged on heads it was not fitted on, from a calibration run's candidates: did a
larger calibration population help? (docs/results/head-fit-population.md, "Tried after db2cb9b").

    knitcap study head-fit --calibrate --mannequins 150 --scans 20 --placements 6 --away 3 --out RUN
    .venv/bin/python scripts/face_model_holdout.py RUN/face-candidates.csv \
        [--seen-mannequins 60 --seen-scans 10]

The heads beyond the installed model's (the first ``--seen-mannequins`` procedural heads and
``--seen-scans`` scan deformations of the tuning stream, in numeric order) are dealt alternately
to halves A and B. Each half is decided (``calibrate.decide_frames``, as ``find_face`` decides) by
the installed model, by a model refitted on the seen heads, and by one refitted on the seen heads
and the other half. Then, of the installed model's refused faces on A and B, how many had a right
candidate at all (nose within 15 mm, direction within 10 degrees: the study's label).
"""

from __future__ import annotations

import argparse
import csv
import math

import numpy as np


def _rows(path: str) -> list[dict]:
    out = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            row: dict = {}
            for k, v in r.items():
                if k in ("subject", "sensor"):
                    row[k] = v
                elif k in ("away", "right"):
                    row[k] = v == "True"
                else:
                    row[k] = float(v) if v not in ("", "nan") else math.nan
            row["placement"] = int(row["placement"])
            out.append(row)
    return out


def main() -> None:
    from knitcap.head.face import (
        CUES,
        MAX_FACE_ANGLE_DEG,
        PRIOR_HALF_WIDTH_DEG,
        choose_candidate,
        default_face_model,
    )
    from knitcap.studies.head_fit.calibrate import _breadth, decide_frames, fit_face_model, frame_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("candidates")
    ap.add_argument("--seen-mannequins", type=int, default=60)
    ap.add_argument("--seen-scans", type=int, default=10)
    a = ap.parse_args()
    rows = _rows(a.candidates)
    subs = sorted({r["subject"] for r in rows}, key=lambda s: (s[:2], int(s[2:])))
    tm, ts = [s for s in subs if s.startswith("tm")], [s for s in subs if s.startswith("ts")]
    seen = set(tm[: a.seen_mannequins] + ts[: a.seen_scans])
    new_tm, new_ts = tm[a.seen_mannequins :], ts[a.seen_scans :]
    half = {"A": set(new_tm[0::2] + new_ts[0::2]), "B": set(new_tm[1::2] + new_ts[1::2])}

    def sel(heads: set) -> list[dict]:
        return [r for r in rows if r["subject"] in heads]

    installed = default_face_model()
    refit_seen = fit_face_model(sel(seen))
    keys = ("faces_refused", "faces_wrong", "away_accepted")
    print("model: faces refused / wrong candidate / turned-away accepted, on A ; on B ; together")
    for name, models in [
        ("installed", {"A": installed, "B": installed}),
        ("refitted on the seen heads", {"A": refit_seen, "B": refit_seen}),
        ("refitted on the seen heads + the other half", {"A": fit_face_model(sel(seen | half["B"])),
                                                          "B": fit_face_model(sel(seen | half["A"]))}),
    ]:  # fmt: skip
        got = {h: decide_frames(models[h], sel(half[h])) for h in ("A", "B")}
        tot = [got["A"][k] + got["B"][k] for k in keys]
        cells = " ; ".join(" / ".join(str(got[h][k]) for k in keys) for h in ("A", "B"))
        faces = got["A"]["faces"] + got["B"]["faces"]
        print(f"{name}: {cells} ; {' / '.join(map(str, tot))} (of {faces} faces)")
    unseen = half["A"] | half["B"]
    logits = installed.logit(np.array([[r[c] for c in CUES] for r in rows], float))
    refused = no_right = 0
    nearest = []
    for idx in frame_rows(rows).values():
        r0 = rows[idx[0]]
        if r0["subject"] not in unseen or r0["away"] or abs(r0["yaw_deg"]) > 25.0:
            continue
        ids = np.array(idx)
        k, _, conf = choose_candidate(
            logits[ids], [rows[i]["ridge"] for i in ids], [rows[i]["paper_ncc"] for i in ids], installed,
            _breadth([rows[i] for i in ids]),
        )  # fmt: skip
        angle = PRIOR_HALF_WIDTH_DEG * math.sqrt(max(rows[ids[k]]["angle"], 0.0)) if k >= 0 else 0.0
        if k >= 0 and conf[k] >= installed.min_confidence and angle <= MAX_FACE_ANGLE_DEG:
            continue
        refused += 1
        if not any(rows[i]["right"] for i in ids):
            no_right += 1
            nearest.append(min(rows[i]["nose_error_mm"] for i in ids))
    span = f" (nearest candidate {min(nearest):.0f}-{max(nearest):.0f} mm off)" if nearest else ""
    print(f"installed model's refused faces on A and B: {refused}; with no right candidate: {no_right}{span}")


if __name__ == "__main__":
    main()
