"""Fit the face model (:mod:`knitcap.head.face`) on the labelled tuning population.

1. The ranking model: L2-regularised logistic regression of "this candidate is the face" on the
   standardised cues (with their squares and pairwise products, standardised) of every candidate
   of every tuning frame (scipy's L-BFGS on the exact
   log-likelihood gradient).
2. The confidence: Platt scaling, a one-dimensional logistic regression of "the chosen candidate
   (the best-ranked one) is the face" on its ranking score, over the tuning frames, heads turned
   away included (for them it is never the face).
3. The refusal threshold ``min_confidence``: on the tuning frames, the confidence that separates
   the faces (|yaw| <= 25 degrees) from the heads turned away, midway between the two groups when
   they separate, else the one with the fewest errors, a missed refusal counting twice. A head
   turned away whose chosen face lies more than ``MAX_FACE_ANGLE_DEG`` from the camera is refused
   for its angle whatever its confidence, and does not count here.
4. An out-of-sample estimate (:func:`cross_validate`): the model fitted on some heads and judged on
   the others' frames, as :func:`knitcap.head.face.find_face` decides (the best-ranked candidate with
   a nose, refused below the threshold or beyond the angle); stored in the model's ``meta``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.head.face import (
    CUES,
    MAX_FACE_ANGLE_DEG,
    PRIOR_HALF_WIDTH_DEG,
    FaceModel,
    choose_candidate,
    foremost_tip,
    has_nose,
    quadratic_features,
)

FloatArray = NDArray[np.float64]


def frame_rows(rows: list[dict[str, Any]]) -> dict[tuple[Any, Any, Any], list[int]]:
    """The indices of candidate ``rows`` per frame (subject, sensor, placement), in row order."""
    frames: dict[tuple[Any, Any, Any], list[int]] = {}
    for i, r in enumerate(rows):
        frames.setdefault((r["subject"], r["sensor"], r["placement"]), []).append(i)
    return frames


def fit_logistic(x: FloatArray, y: FloatArray, l2: float = 1.0) -> tuple[FloatArray, float]:
    """Weights and bias of the logistic regression of ``y`` (0/1) on ``x`` (n, k) with an L2
    penalty ``l2`` on the weights (not the bias)."""
    from scipy.optimize import minimize

    k = x.shape[1]

    def loss(theta: FloatArray) -> tuple[float, FloatArray]:
        w, b = theta[:k], theta[k]
        z = x @ w + b
        # log(1 + exp(z)) - y z, stably
        ll = np.logaddexp(0.0, z) - y * z
        p = 1.0 / (1.0 + np.exp(-z))
        g = p - y
        grad = np.concatenate([x.T @ g + l2 * w, [g.sum()]])
        return float(ll.sum() + 0.5 * l2 * w @ w), grad

    res = minimize(loss, np.zeros(k + 1), jac=True, method="L-BFGS-B")
    return res.x[:k], float(res.x[k])


def choose_threshold(face_conf: FloatArray, away_conf: FloatArray) -> float:
    """The refusal threshold (see the module docstring)."""
    if len(face_conf) == 0 or len(away_conf) == 0:
        return 0.5
    lo, hi = float(np.max(away_conf)), float(np.min(face_conf))
    if lo < hi:
        return 0.5 * (lo + hi)
    cands = np.unique(np.concatenate([face_conf, away_conf]))
    best, best_cost = 0.5, math.inf
    for t in cands:
        cost = np.sum(face_conf < t) + 2.0 * np.sum(away_conf >= t)
        if cost < best_cost:
            best, best_cost = float(t), float(cost)
    return best


#: The face model's cues are clipped to these quantiles of the calibration's candidates (each
#: cue's 2.5 % and 97.5 %): beyond the data a quadratic score is unbounded, and a turned-away
#: head's neck (the tip 28 cm under the crown, ``tip_depth`` 24) had scored 1.00.
CLIP_QUANTILE = 0.025
#: The L2 penalty of the face model's logistic fit (on its 65 standardised features).
FACE_L2 = 3.0
#: The cues whose evidence for a face only grows one way (+1: the higher the more face-like, -1: the
#: lower), and the quantile of the right candidates' values at which each is saturated on that side
#: (:func:`saturation_bounds`): a quadratic score, fitted where most faces are, bends down again
#: beyond them and had refused a face for the strength of its evidence (a nose ridge 3.0 SD and a
#: relief 2.4 SD above the mean, scored -0.98, confidence 0.11). None (the default): clipped to the
#: :data:`CLIP_QUANTILE` quantiles alone. Saturating did not help when cross-validated by head on
#: the tuning population (``scripts/face_model_cv.py``; 1,260 faces, 630 turned away): on ten random
#: 2-fold splits, 56.7 faces refused unsaturated, 55.5 and 55.2 saturated at q = 0.75 and 0.975
#: (fewer on 5 and 6 splits, more on 4 and 2), within the splits' own range of 44-64.
MONOTONE_CUES = {"measure": -1, "prominence": 1, "ridge": 1, "ncc": 1, "relief": 1, "angle": -1}
SATURATION_QUANTILE: float | None = None


def _breadth(rows: list[dict[str, Any]]) -> list[float]:
    """The rows' breadth deviations (degrees; NaN, not judged, in rows of runs before the gate)."""
    return [float(r.get("breadth_deg", math.nan)) for r in rows]


def saturation_bounds(
    x: FloatArray, right: NDArray[np.bool_], lo: FloatArray, hi: FloatArray, q: float
) -> tuple[FloatArray, FloatArray]:
    """The clip bounds ``lo``, ``hi`` (per cue of ``x``, (n, len(CUES))) with each cue of
    :data:`MONOTONE_CUES` saturated on its favourable side at the ``q`` quantile of the right
    candidates' values (its 1 - ``q`` quantile for a cue favourable low), never beyond the bounds
    given nor across the other one."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"saturation quantile must lie in (0, 1), got {q}")
    if not np.any(right):
        raise ValueError("saturation needs right candidates")
    lo, hi = lo.copy(), hi.copy()
    for name, sign in MONOTONE_CUES.items():
        k = CUES.index(name)
        if sign > 0:
            hi[k] = max(lo[k], min(hi[k], float(np.quantile(x[right, k], q))))
        else:
            lo[k] = min(hi[k], max(lo[k], float(np.quantile(x[right, k], 1.0 - q))))
    return lo, hi


def fit_face_model(
    rows: list[dict[str, Any]],
    *,
    l2: float = FACE_L2,
    quadratic: bool = True,
    meta: dict[str, Any] | None = None,
    clip_quantile: float | None = CLIP_QUANTILE,
    saturation_quantile: float | None = SATURATION_QUANTILE,
) -> FaceModel:
    """The face model from candidate rows (:func:`.trials.face_candidate_rows`): logistic on the
    standardised cues, clipped to their ``clip_quantile`` and 1 - ``clip_quantile`` quantiles
    (None: not clipped) and, with ``saturation_quantile``, the monotone cues saturated on their
    favourable side (:func:`saturation_bounds`; the bounds not saturated are then, without
    ``clip_quantile``, the data's own range, so that the model stays finite and writable), with
    ``quadratic`` also on their squares and pairwise products."""
    x = np.array([[r[c] for c in CUES] for r in rows], float)
    y = np.array([1.0 if r["right"] else 0.0 for r in rows])
    lo = hi = None
    if clip_quantile is not None:
        lo, hi = np.quantile(x, clip_quantile, axis=0), np.quantile(x, 1.0 - clip_quantile, axis=0)
    if saturation_quantile is not None:
        base = (x.min(axis=0), x.max(axis=0)) if lo is None or hi is None else (lo, hi)
        lo, hi = saturation_bounds(x, y > 0.5, *base, saturation_quantile)
    if lo is not None and hi is not None:
        x = np.clip(x, lo, hi)
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    z = (x - mean) / scale
    e_mean = e_scale = None
    if quadratic:
        q = quadratic_features(z)
        e_mean, e_scale = q.mean(axis=0), q.std(axis=0)
        e_scale = np.where(e_scale > 1e-12, e_scale, 1.0)
        z = (q - e_mean) / e_scale
    w, b = fit_logistic(z, y, l2)
    logits = z @ w + b
    # per frame: the chosen (best-ranked) candidate
    frames = frame_rows(rows)
    chosen_logit, chosen_right, away, yaw, angle = [], [], [], [], []
    # the threshold is set without the breadth gate (has_nose's ridge alone): the gate is a veto on
    # top of it, and a threshold fitted behind the veto would spend what the veto gained (the side
    # views it refuses) on accepting the backs of heads it cannot see (cross-validated by head:
    # turned-away heads accepted 4 -> 10 of 630 on two folds that way, 4 -> 0 with the veto on top)
    nosed = has_nose([r["ridge"] for r in rows])
    for idx in frames.values():
        # the best-ranked candidate with a nose: find_face's choice except on the paper's path,
        # which needs the very confidence fitted here (choose_candidate applies it afterwards)
        ranked = np.where(nosed[idx], logits[idx], -np.inf)
        if not np.any(nosed[idx]):
            continue  # refused without a score (no nose): not a point of the confidence's fit
        j = idx[int(np.argmax(ranked))]
        chosen_logit.append(logits[j])
        chosen_right.append(1.0 if rows[j]["right"] else 0.0)
        away.append(rows[j]["away"])
        yaw.append(abs(rows[j]["yaw_deg"]))
        angle.append(PRIOR_HALF_WIDTH_DEG * math.sqrt(max(rows[j]["angle"], 0.0)))
    cl, cr = np.array(chosen_logit), np.array(chosen_right)
    pw, pb = fit_logistic(cl[:, None], cr, l2=1e-6)
    conf = 1.0 / (1.0 + np.exp(-(pw[0] * cl + pb)))
    away_a = np.array(away, bool)
    by_angle = np.array(angle) > MAX_FACE_ANGLE_DEG
    face_sel = ~away_a & (np.array(yaw) <= 25.0)
    t = choose_threshold(conf[face_sel], conf[away_a & ~by_angle])
    info = dict(meta or {})
    info.update(
        fitted=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        candidates=len(rows),
        frames=len(frames),
        frames_away=int(away_a.sum()),
        chosen_right_rate=float(cr[~away_a].mean()) if np.any(~away_a) else math.nan,
        tuning_faces_refused=int(np.sum(conf[face_sel] < t)),
        tuning_away_accepted=int(np.sum((conf[away_a] >= t) & ~by_angle[away_a])),
        l2=l2,
        clip_quantile=clip_quantile,
        saturation_quantile=saturation_quantile,
    )
    return FaceModel(
        mean, scale, w, b, (float(pw[0]), float(pb)), float(t), info, quadratic, e_mean, e_scale, lo, hi
    )


def decide_frames(model: FaceModel, rows: list[dict[str, Any]]) -> dict[str, int]:
    """How ``model`` decides the frames of candidate ``rows`` as :func:`knitcap.head.face.find_face`
    decides them (:func:`knitcap.head.face.choose_candidate`), refused below the threshold or beyond
    the angle, the nose tip taken as :func:`knitcap.head.face.foremost_tip` takes it. Returns the
    faces refused, the faces given a wrong candidate, the
    turned-away heads accepted, and the counts of face and turned-away frames (a face: a frame with
    |yaw| <= 25 degrees, not turned away)."""
    logits = model.logit(np.array([[r[c] for c in CUES] for r in rows], float))
    frames = frame_rows(rows)
    out = {"faces_refused": 0, "faces_wrong": 0, "away_accepted": 0, "faces": 0, "away": 0}
    for idx in frames.values():
        ids = np.array(idx)
        k, _, conf = choose_candidate(
            logits[ids],
            [rows[i]["ridge"] for i in ids],
            [rows[i]["paper_ncc"] for i in ids],
            model,
            _breadth([rows[i] for i in ids]),
        )
        accepted, j = False, -1
        if k >= 0:
            j = int(ids[k])
            angle = PRIOR_HALF_WIDTH_DEG * math.sqrt(max(rows[j]["angle"], 0.0))
            accepted = bool(conf[k] >= model.min_confidence) and angle <= MAX_FACE_ANGLE_DEG
            if "forward" in rows[j]:  # the nose tip find_face takes (rows of older runs lack it)
                j = int(
                    ids[
                        foremost_tip(
                            k,
                            [(rows[i]["q"], rows[i]["phi"]) for i in ids],
                            [rows[i]["forward"] for i in ids],
                            [rows[i]["ridge"] for i in ids],
                        )
                    ]
                )
        if rows[ids[0]]["away"]:
            out["away"] += 1
            out["away_accepted"] += int(accepted)
        elif abs(rows[ids[0]]["yaw_deg"]) <= 25.0:
            out["faces"] += 1
            out["faces_refused"] += int(not accepted)
            out["faces_wrong"] += int(accepted and not rows[j]["right"])
    return out


def cross_validate(
    rows: list[dict[str, Any]],
    *,
    folds: int = 2,
    l2: float = FACE_L2,
    quadratic: bool = True,
    saturation_quantile: float | None = SATURATION_QUANTILE,
    seed: int | None = None,
) -> dict[str, int]:
    """Fit the model on the heads of all folds but one and decide the frames of the one left out
    (:func:`decide_frames`), for every fold; heads are dealt to folds in their sorted order
    (head k to fold k mod ``folds``), or with ``seed`` in the order of
    ``np.random.default_rng(seed).permutation`` of that sorted list (a repeatable random split).
    Returns the summed counts."""
    subjects = sorted({r["subject"] for r in rows})
    if folds < 2 or len(subjects) < folds:
        raise ValueError(f"cross-validation needs at least {folds} heads and 2 folds")
    if seed is not None:
        subjects = [subjects[i] for i in np.random.default_rng(seed).permutation(len(subjects))]
    total: dict[str, int] = {}
    for k in range(folds):
        test = {s for i, s in enumerate(subjects) if i % folds == k}
        model = fit_face_model(
            [r for r in rows if r["subject"] not in test],
            l2=l2,
            quadratic=quadratic,
            saturation_quantile=saturation_quantile,
        )
        for key, v in decide_frames(model, [r for r in rows if r["subject"] in test]).items():
            total[key] = total.get(key, 0) + v
    return total
