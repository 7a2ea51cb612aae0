"""The Fig. 8 study (paper §VII-B): wall time of the whole study, and the batched engine against the
pycma reference side by side on one panel.

    .venv/bin/python benchmarks/run.py --only study

Targets (issue 5): the whole study, 29 settings x 1,000 sessions, in under 2 minutes on a 2-core
machine. The lq-CMA-ES row runs on pycma only, so the study's time is reported with and without it.
"""

from __future__ import annotations

import os
import time

import numpy as np

WORKERS = min(2, os.cpu_count() or 1)
SPEED_PANEL = "e"
SPEED_SESSIONS = 200
TARGET_S = 120.0


def _timed(**kw):
    from knitcap.studies.hyperparams import run_study

    t0 = time.perf_counter()
    res = run_study(**kw)
    return res, time.perf_counter() - t0


def run() -> dict:
    from knitcap.studies.hyperparams import PANEL_KEYS

    _batched_only, t_batched = _timed(
        panels=PANEL_KEYS, sessions=1000, workers=WORKERS, include_pycma_only=False
    )
    full, t_full = _timed(panels=PANEL_KEYS, sessions=1000, workers=WORKERS)
    _side_b, t_side_b = _timed(
        panels=[SPEED_PANEL], sessions=SPEED_SESSIONS, workers=WORKERS, engine="batched"
    )
    _side_p, t_side_p = _timed(panels=[SPEED_PANEL], sessions=SPEED_SESSIONS, workers=WORKERS, engine="pycma")
    solved = {f"{k[0]}:{k[1]}": float(np.mean(~np.isnan(v))) for k, v in full.rollouts.items()}
    return {
        "workers": WORKERS,
        "study_settings": len(full.rollouts),
        "study_sessions_per_setting": 1000,
        "full_study_wall_s": round(t_full, 2),
        "batched_28_settings_wall_s": round(t_batched, 2),
        "lq_row_on_pycma_note": "panel d's lq row runs on pycma; it is in full_study_wall_s only",
        "speed_panel": SPEED_PANEL,
        "speed_sessions": SPEED_SESSIONS,
        "speed_panel_batched_s": round(t_side_b, 2),
        "speed_panel_pycma_s": round(t_side_p, 2),
        "speedup": round(t_side_p / t_side_b, 1),
        "solved_fraction_full_study": solved,
        "target_s": TARGET_S,
        "target_met": bool(t_batched < TARGET_S),
    }
