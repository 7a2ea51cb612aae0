"""The faces of population runs split by the sensor's readings at the true nose
(``nose_readings``, from the truth): where the nose and heading targets are missed, and which
faces were refused (docs/results/head-fit-population.md).

    .venv/bin/python scripts/head_fit_nose_seen.py docs/results/head-fit-population*/population-trials.csv
"""

from __future__ import annotations

import csv
import statistics
import sys

BANDS = (("none", 0, 0), ("1-9", 1, 9), ("10 or more", 10, 10**9))


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit("usage: head_fit_nose_seen.py TRIALS.csv [TRIALS.csv ...]")
    print(
        "run | readings at the true nose | accepted faces | nose > 10 mm | nose > 20 mm | heading > 5 deg"
        " | median nose mm | refused faces"
    )
    for path in sys.argv[1:]:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            if "nose_readings" not in (reader.fieldnames or ()):
                print(f"{path} | no nose_readings column (a run from before the column was added): skipped")
                continue
            faces = [r for r in reader if r["away"] == "False"]
        rows = [r for r in faces if r["refused"] == "False"]
        for name, lo, hi in BANDS:
            g = [r for r in rows if lo <= int(r["nose_readings"]) <= hi]
            refused = sum(r["refused"] == "True" and lo <= int(r["nose_readings"]) <= hi for r in faces)
            nose = [float(r["nose_error_mm"]) for r in g]
            heading = [float(r["heading_error_deg"]) for r in g]
            med = f"{statistics.median(nose):.1f}" if nose else "-"
            print(
                f"{path} | {name} | {len(g)} | {sum(x > 10 for x in nose)} | {sum(x > 20 for x in nose)} | "
                f"{sum(x > 5 for x in heading)} | {med} | {refused}"
            )


if __name__ == "__main__":
    main()
