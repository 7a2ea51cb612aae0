"""The outcome map's and the learning report's writers, on made-up rows (no simulation)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from knitcap.worlds.cloth.learning import plot_paths
from knitcap.worlds.cloth.outcome_map import MAP_SCHEMA, plot_map, success_band, write_rows


def _rows() -> list[dict]:
    rows = []
    for cfg, band in (("a", (0.6, 0.9)), ("b", (0.7, 0.8))):
        for phi in (0.3, 0.6, 0.7, 0.8, 0.9, 1.2):
            slip = phi < band[0]
            ok = band[0] <= phi <= band[1]
            rows.append(
                {
                    "config": cfg,
                    "head_scale": 1.0,
                    "phi": phi,
                    "outcome": "successful" if ok else "failed",
                    "theta_fail": None if ok else (1.2 if slip else 3.14159),
                    "peak_pinch_force": 5.0 - phi,
                    "slip": slip,
                    "rim_height": 0.3 if ok else None,
                    "crown_coverage": 1.0 if ok else None,
                    "wall_time": 1.0,
                }
            )
    return rows


def test_success_band() -> None:
    rows = _rows()
    assert success_band(rows, "a") == (0.6, 0.9)
    assert success_band(rows, "b") == (0.7, 0.8)
    assert success_band(rows, "missing") is None


def test_map_figure_and_tables(tmp_path: Path) -> None:
    rows = _rows()
    png = plot_map(rows, tmp_path / "fig" / "map.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    write_rows(rows, tmp_path / "map.csv", tmp_path / "map.json")
    with open(tmp_path / "map.csv", newline="") as fh:
        back = list(csv.DictReader(fh))
    assert len(back) == len(rows) and back[0]["config"] == "a"
    data = json.loads((tmp_path / "map.json").read_text())
    assert data["schema"] == MAP_SCHEMA and data["bands"]["b"] == [0.7, 0.8]


def test_learned_paths_figure(tmp_path: Path) -> None:
    sessions = [
        {"seed": 1, "rollouts": 18, "mean": [1.3, 1.2, 0.8, 0.7, 0.5, 0.9]},
        {"seed": 2, "rollouts": 27, "mean": [0.9, 0.8, 1.3, 0.3, 1.3, 0.6]},
    ]
    png = plot_paths(sessions, (0.6, 0.85), tmp_path / "paths.png")
    assert png.stat().st_size > 10_000
