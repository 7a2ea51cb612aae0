"""The error of the §III pipeline, measured: the perceived-head model of the cloth world (issue 15).

The procedural mannequin is placed ``trials`` times on the table (yaw uniform in +-20 degrees,
position uniform in +-10 cm, as in the §VII-A study, :mod:`knitcap.studies.head_fit`), rendered by
the virtual Kinect with its noise and fitted by :func:`knitcap.head.pipeline.fit_head`. Each fit is
compared with the true ellipsoid *in the true head's frame*: the centre offset (u, v, w), the ratios
of the semi-axes (a, and b and c, which the pipeline ties), and the rotation from the true to the
fitted head frame as a rotation vector (about u, v, w). The means and standard deviations (ddof 1)
of these nine numbers are the model the cloth world samples its perceived head from
(:data:`knitcap.worlds.cloth.variability.PERCEPTION_ERROR`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from knitcap.errors import KnitcapError

PERCEPTION_SCHEMA = "knitcap.cloth-perception-error/1"
FIELDS = ("du", "dv", "dw", "log_a", "log_b", "log_c", "rot_u", "rot_v", "rot_w")


def perception_errors(trials: int = 10, seed: int = 0, generations: int = 30) -> dict[str, Any]:
    """Fit ``trials`` rendered placements of the mannequin; return the per-trial errors and their
    means and SDs (module docstring). Lengths in metres, angles in radians."""
    from scipy.spatial.transform import Rotation

    from knitcap.studies.head_fit.paper import _placements, mannequin_subject, run_trial

    if trials < 2:
        raise KnitcapError("the perception-error measurement needs at least 2 trials (it reports SDs)")
    subject = mannequin_subject()
    assert subject.truth is not None
    rng = np.random.default_rng(seed)
    rows = []
    for i, (yaw, xy) in enumerate(_placements(trials, rng)):
        trial, head, frame = run_trial(subject, i, yaw, xy, seed=seed * 1000 + i, generations=generations)
        r, c = frame.mesh2world[:3, :3], frame.mesh2world[:3, 3]
        t = subject.truth
        true_center = r @ t.center + c
        true_rot = r @ t.head2world
        fit = head.ellipsoid
        d = true_rot.T @ (fit.center - true_center)
        # the fitted frame's axes, matched to the true ones (the fit's u may point the other way)
        fit_rot = np.asarray(fit.head2world, float).copy()
        for k in range(3):
            if float(fit_rot[:, k] @ true_rot[:, k]) < 0:
                fit_rot[:, k] *= -1.0
        if np.linalg.det(fit_rot) < 0:
            fit_rot[:, 0] *= -1.0
        rot = Rotation.from_matrix(true_rot.T @ fit_rot).as_rotvec()
        ratios = np.asarray(fit.semi_axes, float) / np.asarray(t.semi_axes, float)
        rows.append(
            {
                "trial": i,
                "yaw_deg": yaw,
                "du": float(d[0]),
                "dv": float(d[1]),
                "dw": float(d[2]),
                "log_a": math.log(ratios[0]),
                "log_b": math.log(ratios[1]),
                "log_c": math.log(ratios[2]),
                "rot_u": float(rot[0]),
                "rot_v": float(rot[1]),
                "rot_w": float(rot[2]),
                "rmsd_visible": trial.rmsd_visible_mm / 1000.0,
            }
        )
    table = np.array([[r[f] for f in FIELDS] for r in rows])
    return {
        "schema": PERCEPTION_SCHEMA,
        "trials": trials,
        "seed": seed,
        "generations": generations,
        "fields": list(FIELDS),
        "mean": dict(zip(FIELDS, table.mean(axis=0).tolist(), strict=True)),
        "sd": dict(zip(FIELDS, table.std(axis=0, ddof=1).tolist(), strict=True)),
        "rows": rows,
    }
