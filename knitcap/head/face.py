"""Step (b) of paper §III-A by evidence: which symmetry minimum is the face, where is its nose tip,
and how sure is that (issue 14, item 1).

The paper picks, among the local minima of the symmetry measure, the axis whose nose-template NCC
is best, and we refused below an NCC of 0.83. That single threshold cannot tell "no face" from "a
face unlike the template" (a smooth-faced head matched at 0.80-0.82). Here each candidate axis is
judged by the cues the geometry gives (:func:`axis_cues`):

* ``measure``: the symmetry measure (0 symmetric .. 1 not);
* ``prominence``: the nose as the most protruding point of the symmetry profile (the range
  image's column on the axis): its height above the higher of the profile's points 24 mm above
  and below it (a face's nose stands 10-30 mm out of both; the brow under a sloping forehead and
  the chin over the neck stand out of one side only; the back of a head is a smooth arc);
* ``ridge``: the nose ridge's curvature across the axis at the tip: its height above the mean
  of the surface 21 mm either side (a nose is narrow; an ear's rim, a cheek or a skull are not);
* ``nasion`` and ``chin``: the profile's order forehead - nose - lips - chin: the dip between the
  eyes 2-6 cm above the tip, and the chin bump below the dip under the nose;
* ``eyes``: the eye sockets 33 mm either side and 35 mm above the tip, behind the chord from the
  bridge to the temples (a convex skull stands in front of it);
* ``tip_depth``: how far below the top of the head the tip lies, as the squared deviation from
  the usual 13 cm in units of 3 cm;
* ``ncc``: the paper's nose-template NCC at the tip, one cue among the others, on the range image
  smoothed over 5 x 5 cells (:data:`SMOOTH_CELLS`) and so with its isolated empty cells filled (a
  640 x 480 stereo or time-of-flight camera leaves about a
  third of the 3 mm cells of a head at 1 m empty, and the raw template window then rarely has the
  60 % of valid cells it needs: the cue was "no evidence" on most frames of the D435);
* ``relief``: the same NCC after the best quadratic surface is taken out of the window and of the
  template: the nose ridge and the eye sockets alone. The plain NCC is 0.5-0.8 on the back of a
  head too (the template is a nose on a face that curves back, and a skull curves back); the
  relief's is about 0.8 on faces and below about 0.3 on the back of a head;
* ``angle``: the prior that the face is toward the camera within about +-60 degrees (§VII-A's
  set-up), as (angle / 60 degrees)^2.

Where no template window fits (fewer than 60 % of its cells have a reading), ``ncc`` and
``relief`` are :data:`NO_WINDOW_NCC` and :data:`NO_WINDOW_RELIEF`, about the mean of those that
have one on the tuning population: standardised about zero, no evidence either way. (They were 0,
and the model could not tell "no window" from "a window and no match": it had to allow a face
with an NCC of 0, and scored a turned-away head's ear whose window matched at 0.03-0.08 a face at
0.99.)

A logistic model over these cues, their squares and pairwise products (weights in
``face_model.json``, fitted by ``knitcap study head-fit --calibrate`` on a labelled tuning
population: a candidate is right when its nose tip is within 15 mm and its direction within 10
degrees of the truth) ranks the candidates; a second
logistic map (Platt scaling) of the chosen one's score, fitted on the same population, is the
reported ``confidence``: the probability that the face found is the face.

Each axis is judged with two nose-tip hypotheses where they differ by more than
:data:`TIP_HYPOTHESIS_APART`: the profile's most prominent peak, and the template's best row (a
large, wide nose's ridge stands nearly as high 3 cm above the tip as the tip does, and the
profile's most prominent peak is then a lip or the chin); both are candidates of the model.

The nose tip of a candidate is read off the smoothed profile (its depth at the tip row, its height
at the vertex of a parabola through the rows within 9 mm), not taken as the frontmost point of the
cloud there: that point is a noise maximum, and it lies above the tip on a noisy sensor. Where the
nose's front then goes on down nearly vertically (the profile stays within :data:`TIP_FRONT_DROP`
of its highest value), the peak and the vertex can be any row of that front, and the tip is taken
halfway down it (:func:`_front_end`): on the report population, the fits whose nose was found
10-19 mm too high with the nose in the data were such fronts (a blunt or flat-fronted nose whose
profile changes by 1-2 mm over 12 mm of height).

Once a face is chosen, its plane is turned about the skull's centre by mirroring the nose region
(:mod:`knitcap.head.mirror`, ``mirror=True``), and the nose tip is read again on the turned axis
(:func:`_mirrored_axis`): the symmetry measure hardly tells the planes through the skull's centre
apart, since most of a head is close to a sphere. The decision is made before, on the cues of the
plane as the measure chose it.

A candidate whose tip does not stand out of the surface 21 mm either side at all (``ridge`` <=
:data:`MIN_RIDGE`: no nose, not even a skull's curve) is never the face, whatever the model scores:
the quadratic model is fitted where faces are, and beyond them it can extrapolate. Nor is one whose
symmetry plane lies along the head instead of across it (:data:`BREADTH_GATE_DEG` from the breadth
axis of the top of the head, :func:`head_breadth_axis`): an ear or a cheek of a head seen from the
side. Both are vetoes on top of the model and its threshold, which is set without them.

Decision: the paper's choice (best NCC) stands where the paper is confident (NCC >= 0.83) and the
evidence agrees that it is a face; otherwise the best-ranked candidate is taken. On the paper's
path, the profile's tip on the paper's axis replaces the template's nose where the two lie within
``PAPER_TIP_AGREE`` of each other. Of the two tip hypotheses of the chosen axis, the one whose
profile stands more than :data:`TIP_FORWARD_MARGIN` further forward gives the nose tip
(:func:`foremost_tip`): the chosen hypothesis says that this axis is the face, and the nose tip is
the face profile's foremost point (on the report population the template's row had put it on the
nose's underside, 11-19 mm from the tip, while the profile's peak on the same axis was 2-4 mm off).
The fit is
refused only when the head is turned away (the face found is turned more than
``max_face_angle_deg`` from the camera, or the confidence that any candidate is a face is below
``min_confidence``: no face toward the camera) or when what was segmented is not a head (no
mirror-symmetric shape at all). ``face_toward`` (a direction the user knows) replaces the camera
in the prior and narrows the search to +-35 degrees around it; nothing is refused for its angle,
nor for its confidence: the user's word that the face is there stands, and the best candidate with
a nose is taken below the threshold too (``method`` ``"toward"``, its confidence reported). Without
it, a face whose nose lies in a hole of the data is refused like a head turned away (the study's
faces refused on the report population: on 8 of 14 the sensor had no reading within 2 cm of the
true tip), and the refusal says both; with it, those 14 were fitted (docs/head-model.md). Only
where no candidate about the given direction has a nose is the fit refused. Whether the nose of the face
found may lie in a hole is checked after this step (:mod:`knitcap.head.nose_hole`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.head.symmetry import (
    AxisCandidate,
    SymmetryResult,
    face_angle_deg,
    nose_along_axis,
    nose_on_axis,
    nose_template,
    symmetry_candidates,
    template_tip_row,
)

FloatArray = NDArray[np.float64]
CUES = (
    "measure", "prominence", "ridge", "nasion", "chin", "eyes", "tip_depth", "ncc", "relief", "angle",
)  # fmt: skip
#: The nose tip's usual depth below the top of the visible head and its spread (m): the cue is the
#: squared standardised deviation from it.
TIP_DEPTH = (0.13, 0.03)
MODEL_PATH = Path(__file__).with_name("face_model.json")
PAPER_MIN_NCC = 0.83
#: On the paper's path, the profile's nose tip replaces the template's when they are this close (m):
#: closer than the brow (the nasion lies 2-6 cm above the tip) and the chin (3-9 cm below), so that
#: the two are on the same nose. It was 15 mm; on the tuning population the one fit where they were
#: further apart (18 mm) had the template's row 24 mm off the true tip and the profile's 5.7 mm.
PAPER_TIP_AGREE = 0.04
PRIOR_HALF_WIDTH_DEG = 60.0
#: The template's best row on an axis is judged as a second nose tip where it lies further than
#: this (m) from the profile's.
TIP_HYPOTHESIS_APART = 0.009
#: Of two nose-tip hypotheses on the chosen axis, the other one's tip replaces the chosen one's where
#: the smoothed profile stands further forward there by more than this (m): the nose tip is the
#: profile's foremost point, and the face model, trained to tell a face (nose within 15 mm) from
#: none, does not rank two tips of one face by how close they are. 3 mm is about twice the profile's
#: noise on the active-stereo camera (its depth error is 4 mm a pixel at 1 m, then smoothed); on
#: the tuning population smaller margins swapped in noise bumps of the D435 (a tip 27-31 mm off)
#: and larger ones changed nothing more.
TIP_FORWARD_MARGIN = 0.003
#: The nose's front, followed down from the profile's tip (:func:`_front_end`), goes on while the
#: profile stays within this (m) of its highest value from the tip on; below it the nose's underside
#: falls away. Chosen on the tuning population (the variants tried, 1.5-3 mm and where on the front
#: the tip is put, in docs/results/head-fit-population.md, "The nose tip on a flat front"); 3 mm is
#: also :data:`TIP_FORWARD_MARGIN`, about twice the profile's noise on the active-stereo camera.
TIP_FRONT_DROP = 0.003
#: The cues that read the surface beside the axis (``ridge``, ``eyes``) take, where the cell at
#: their distance is empty, the first reading up to this many cells (3 mm each) further out: a
#: Kinect v1 leaves the cells 21 mm either side of a nose tip empty in its shadow on some frames of a
#: head turned by 30 degrees, and the ridge was then "no nose" and the face refused.
SIDE_REACH = 3
#: The cues read the range image (3 mm cells) smoothed by the NaN-aware mean over this many cells
#: square (:func:`_smoothed`). It was 3 (9 mm); 5 (15 mm, still narrower than a nose's ridge) was
#: chosen on the tuning population seen from a spread of cameras (0.7-1.3 m, 30-60 degrees: an
#: active-stereo camera's depth error grows with the square of the range, 6 mm a pixel at 1.2 m),
#: where the face model's cross-validated refusals of faces went 76 -> 44 of 1,260 and its turned-away
#: heads accepted 6 -> 2 of 630 (docs/results/head-fit-population.md, "The camera spread").
SMOOTH_CELLS = 5
#: ``ncc`` and ``relief`` of a candidate whose template window has too few readings (module
#: docstring): about the means over the tuning population's candidates with a window (0.605 and
#: 0.047 with the 3-cell smoothing at the paper's camera; 0.619 and 0.051 with the 5-cell one and the
#: spread of cameras).
NO_WINDOW_NCC = 0.6
NO_WINDOW_RELIEF = 0.05
#: A face found further than this from the camera is a head turned away (degrees).
MAX_FACE_ANGLE_DEG = 80.0
#: A candidate whose tip stands no higher than this (m) above the surface 21 mm either side (the
#: ``ridge`` cue) is never the face, whatever the model scores: nothing stands out there, neither
#: a nose nor even the convex curve of a skull (about 2 mm on a head). Every right candidate of the
#: tuning population had a ridge of 2.3 mm or more, and the gate changed no decision there (one
#: choice among wrong candidates); it keeps the quadratic model from extrapolating: on the report
#: population the back of a head seen by the time-of-flight camera (ridge -7 mm, template NCC
#: -0.54, no prominence) scored 1.00.
MIN_RIDGE = 0.0
#: The head's breadth, seen from above (:func:`head_breadth_axis`): the face's symmetry plane is
#: across the head's breadth, so a candidate whose plane's normal lies more than this (degrees)
#: from the breadth axis of the top of the head is not the face, whatever the model scores. On the
#: tuning population the breadth axis lay within 26 degrees of the true one on all 360 face frames
#: and within 28 on all 90 turned-away frames (median 2-6); the turned-away heads the model accepted (turned
#: 98-136 degrees, an ear or a cheek taken for the nose) had their candidates 85-90 degrees off.
BREADTH_GATE_DEG = 50.0
#: The breadth is read off the head points within this (m) of the top of the head.
BREADTH_TOP = 0.10
#: A top whose horizontal section is rounder than this (short / long axis) has no breadth axis.
BREADTH_MAX_SECTION = 0.92
#: The top of the head is seen only from a camera at least this high above it (degrees).
BREADTH_MIN_ELEVATION_DEG = 20.0
#: On the axis refined by mirroring, the nose tip is the profile's highest row within this many
#: rows (3 mm each) of the chosen tip's row.
MIRROR_TIP_ROWS = 3


@dataclass(frozen=True)
class FaceCandidate:
    """A symmetry axis with its cues (:data:`CUES`), its nose tip and its profile's tip row."""

    axis: AxisCandidate
    cues: dict[str, float]
    nose_tip: FloatArray
    tip_row: int
    paper_ncc: float
    paper_row: int
    #: how far forward the smoothed profile stands at the tip (m along the axis direction from the
    #: range image's centre; NaN without a reading): tip hypotheses of one axis are compared by it
    forward: float = math.nan
    #: the angle (degrees, 0-90) between the symmetry plane's normal and the head's breadth axis
    #: (:func:`head_breadth_axis`); NaN where the breadth is not known
    breadth_deg: float = math.nan

    def vector(self) -> FloatArray:
        return np.array([self.cues[k] for k in CUES])


@dataclass(frozen=True)
class FaceResult:
    """The face found: the symmetry result the later steps use, the confidence, how it was chosen
    (``"paper"``: the template's best match, confident; ``"evidence"``: the cue model's best;
    ``"toward"``: the cue model's best about the user's ``face_toward``, below the threshold),
    the angle to the camera (or to ``face_toward``), every candidate with its confidence
    (``scores``) and the index of the one chosen."""

    symmetry: SymmetryResult
    confidence: float
    method: str
    angle_deg: float
    candidates: list[FaceCandidate] = field(default_factory=list)
    scores: FloatArray = field(default_factory=lambda: np.zeros(0))
    chosen: int = -1
    #: the refinement of the chosen plane by mirroring (:meth:`knitcap.head.mirror.MirrorPlane.to_dict`),
    #: None where it was not run
    mirror: dict[str, float | int | None] | None = None

    def to_dict(self) -> dict[str, Any]:
        best = self.chosen if self.chosen >= 0 else (int(np.argmax(self.scores)) if len(self.scores) else -1)
        return {
            "method": self.method,
            "confidence": self.confidence,
            "angle_to_camera_deg": self.angle_deg,
            "n_candidates": len(self.candidates),
            "cues": None if best < 0 else self.candidates[best].cues,
            "mirror": self.mirror,
        }


def _smoothed(depth: FloatArray, size: int = SMOOTH_CELLS) -> FloatArray:
    """The NaN-aware ``size`` x ``size`` mean of a range image (empty where fewer than 15 % of the
    window's cells have a reading)."""
    from scipy.ndimage import uniform_filter

    ok = np.isfinite(depth)
    s = uniform_filter(np.where(ok, depth, 0.0), size, mode="constant")
    n = uniform_filter(ok.astype(float), size, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0.15, s / np.maximum(n, 1e-12), np.nan)


def _finite_mean(x: FloatArray, axis: int) -> FloatArray:
    """The mean of the finite values of ``x`` along ``axis`` (NaN where there are none), without
    warnings."""
    cnt = np.isfinite(x).sum(axis=axis)
    return np.where(cnt > 0, np.nansum(x, axis=axis) / np.maximum(cnt, 1), np.nan)


def _profile(img: Any, q: int, smooth: FloatArray) -> FloatArray:
    """The range image's profile on the mirror axis (half-column q): per row, the smoothed image
    on the axis (the mean of the two columns beside an axis between columns), then a 3-row running
    median against noise spikes, small gaps (<= 3 rows) filled linearly."""
    c = q // 2
    col = smooth[:, c]
    if q % 2 and c + 2 <= smooth.shape[1]:
        col = _finite_mean(smooth[:, c : c + 2], axis=1)
    pad = np.pad(col, 1, constant_values=np.nan)
    win = np.stack([pad[:-2], pad[1:-1], pad[2:]])
    # the median of the finite ones among three (a NaN-free running median, no warnings)
    srt = np.sort(np.where(np.isfinite(win), win, np.inf), axis=0)
    cnt = np.isfinite(win).sum(axis=0)
    med = np.where(
        cnt == 3, srt[1], np.where(cnt == 2, 0.5 * (srt[0] + np.where(cnt == 2, srt[1], 0.0)), srt[0])
    )
    with np.errstate(all="ignore"):
        prof = np.where(np.isfinite(col), med, np.nan)
    ok = np.flatnonzero(np.isfinite(prof))
    if len(ok) >= 2:
        gaps = np.flatnonzero(~np.isfinite(prof))
        gaps = gaps[(gaps > ok[0]) & (gaps < ok[-1])]
        if len(gaps):
            left = ok[np.searchsorted(ok, gaps) - 1]
            right = ok[np.searchsorted(ok, gaps)]
            small = (right - left) <= 4
            g = gaps[small]
            if len(g):
                prof[g] = np.interp(g, ok, prof[ok])
    return prof


def axis_cues(
    points: ArrayLike,
    cand: AxisCandidate,
    toward: ArrayLike | None,
    template: FloatArray,
    tip_row0: int,
    *,
    tip_row: int | None = None,
) -> FaceCandidate:
    """The cues of one candidate axis (see the module docstring); lengths in metres. The nose tip
    is the profile's peak that stands out most (below), or row ``tip_row`` when given (the
    template's best match: :func:`face_candidates` judges both)."""
    img = cand.image
    cell = img.cell
    smooth = _smoothed(img.depth)
    prof = _profile(img, cand.q, smooth)
    n = len(prof)
    up, down = round(0.03 / cell), round(0.018 / cell)  # rows to the chord points above and below
    rows = np.arange(n)
    finite = np.isfinite(prof)
    top_row = int(np.flatnonzero(finite)[0]) if np.any(finite) else 0
    lo_row = top_row + round(0.04 / cell)  # no nose in the top 4 cm
    c = cand.q // 2
    w = round(0.021 / cell)
    ncols = img.depth.shape[1]

    def side_mean(r: NDArray[np.intp], off: int = w) -> FloatArray:
        # per side, the cell ``off`` columns out, or where that one is empty (the shadow a nose
        # casts beside itself on a structured-light or stereo camera) the first reading up to
        # SIDE_REACH further out
        rr = np.clip(r, 0, n - 1)
        vals = []
        for sign in (-1, 1):
            v = np.full(len(rr), np.nan)
            for extra in range(SIDE_REACH + 1):
                k = c + sign * (off + extra)
                if 0 <= k < ncols:
                    v = np.where(np.isfinite(v), v, smooth[rr, k])
            vals.append(v)
        return _finite_mean(np.stack(vals), axis=0)

    # the tip: among the profile's local maxima below the top 4 cm, the one that stands out most
    # of the profile above and below it (both sides) and of the face beside it, and lies furthest
    # forward
    pad = np.where(finite, prof, -np.inf)
    is_max = finite & (pad >= np.roll(pad, 1)) & (pad >= np.roll(pad, -1)) & (rows >= lo_row)
    peaks = rows[is_max]
    if len(peaks) == 0:
        peaks = rows[finite & (rows >= lo_row)] if np.any(finite & (rows >= lo_row)) else rows[finite]
    if len(peaks) == 0:
        peaks = np.array([min(lo_row, n - 1)])
    if tip_row is not None:
        peaks = np.array([int(np.clip(tip_row, 0, n - 1))])
    with np.errstate(all="ignore"):
        higher_side = np.fmax(prof[np.clip(peaks - up, 0, n - 1)], prof[np.clip(peaks + down, 0, n - 1)])
        prom_all = prof[peaks] - higher_side
        ridge_all = prof[peaks] - side_mean(peaks)
    prom_all = np.where(np.isfinite(prom_all), prom_all, -0.05)
    ridge_all = np.where(np.isfinite(ridge_all), ridge_all, -0.05)
    # the nose is also the profile's most protruding point: a peak behind the foremost one pays
    # for the distance (the brow under a sloping forehead, the chin, a lip)
    behind = (
        prof[peaks] - np.nanmax(np.where(finite & (rows >= lo_row), prof, np.nan))
        if np.any(finite & (rows >= lo_row))
        else 0.0
    )
    behind = np.where(np.isfinite(behind), behind, -0.05)
    k = int(np.argmax(prom_all + ridge_all + behind))
    tip = int(peaks[k])
    prominence, ridge = float(prom_all[k]), float(ridge_all[k])
    tip_val = prof[tip] if np.isfinite(prof[tip]) else math.nan
    above = prof[max(0, tip - round(0.06 / cell)) : max(0, tip - round(0.02 / cell))]
    nasion = tip_val - float(np.nanmin(above)) if np.any(np.isfinite(above)) and np.isfinite(tip_val) else 0.0
    dip = prof[tip + round(0.01 / cell) : tip + round(0.035 / cell)]
    chin_zone = prof[tip + round(0.03 / cell) : tip + round(0.09 / cell)]
    if np.any(np.isfinite(dip)) and np.any(np.isfinite(chin_zone)):
        chin = float(np.nanmax(chin_zone) - np.nanmin(dip))
    else:
        chin = -0.02
    # the eye sockets: 33 mm either side of the axis and 35 mm above the tip, behind the chord
    # between the bridge and the temples (51 mm out); a convex skull stands in front of it
    r_eye = np.array([tip - round(0.035 / cell)])
    if r_eye[0] >= 0:
        with np.errstate(all="ignore"):
            bridge = prof[r_eye[0]] if np.isfinite(prof[r_eye[0]]) else np.nan
            sock = side_mean(r_eye, round(0.033 / cell))[0]
            temple = side_mean(r_eye, round(0.051 / cell))[0]
            eyes = 0.5 * (bridge + temple) - sock
    else:
        eyes = np.nan
    eyes = float(eyes) if np.isfinite(eyes) else -0.01
    paper_ncc, paper_row = nose_along_axis(img, cand.q, template, tip_row0)
    smooth_template = _smoothed(template)
    ncc_tip = _ncc_at(smooth, cand.q, smooth_template, tip_row0, tip)
    relief = _ncc_at(smooth, cand.q, smooth_template, tip_row0, tip, detrend=True)
    angle = 0.0 if toward is None else face_angle_deg(cand.d, toward, img.center)
    cues = {
        "measure": cand.measure,
        "prominence": _plausible(prominence, 0.04),
        "ridge": _plausible(ridge, 0.045),
        "nasion": float(np.clip(nasion, -0.03, 0.05)),
        "chin": float(np.clip(chin, -0.03, 0.03)),
        "eyes": float(np.clip(eyes, -0.02, 0.02)),
        "tip_depth": ((tip - top_row) * cell - TIP_DEPTH[0]) ** 2 / TIP_DEPTH[1] ** 2,
        "ncc": ncc_tip if ncc_tip > -1.0 else NO_WINDOW_NCC,  # no window fits: no evidence either way
        "relief": relief if relief > -1.0 else NO_WINDOW_RELIEF,
        "angle": (angle / PRIOR_HALF_WIDTH_DEG) ** 2,
    }
    try:
        nose = nose_on_axis(points, cand, tip)
    except KnitcapError:
        nose = img.center + cand.s_axis * cand.e
        nose[2] = img.row_z(tip)
        cues["ridge"] = -0.05
    else:
        nose = _profile_tip(img, cand, prof, tip, nose)
    return FaceCandidate(cand, cues, nose, tip, paper_ncc, paper_row, float(tip_val))


def _profile_tip(img: Any, cand: AxisCandidate, prof: FloatArray, tip: int, point: FloatArray) -> FloatArray:
    """The nose tip on the smoothed profile rather than the frontmost point: on the axis, at the
    profile's depth at the tip row, and at the height of the vertex of the parabola through the
    profile's rows within 9 mm of it (when it is a maximum within that band), moved halfway down
    the nose's front where that goes on below it (:func:`_front_end`, to its last row less one).
    The frontmost point of a noisy cloud is a noise maximum: above the tip the
    ridge falls slowly and below it the nose's underside steeply, so the noisiest maxima lie above
    the tip (3-13 mm too high on an active-stereo camera seen from 45 degrees above); on a nose
    whose front falls nearly vertically to the tip, the vertex itself can lie anywhere on that
    front. ``point`` when the profile has no value."""
    if not np.isfinite(prof[tip]):
        return point
    out = img.center + cand.s_axis * cand.e + float(prof[tip]) * cand.d
    vertex = float(tip)
    half = max(1, round(0.009 / img.cell))
    rows = np.arange(tip - half, tip + half + 1)
    rows = rows[(rows >= 0) & (rows < len(prof))]
    vals = prof[rows]
    ok = np.isfinite(vals)
    if ok.sum() >= half + 2:
        a2, a1, _ = np.polyfit(rows[ok] - tip, vals[ok], 2)
        if a2 < 0:
            # the vertex is interpolated, never extrapolated past the rows with a reading: where
            # the profile rises to the edge of the shadow under the nose, the tip is that edge
            lo, hi = max(-half, int(rows[ok][0]) - tip), min(half, int(rows[ok][-1]) - tip)
            vertex = tip + float(np.clip(-a1 / (2 * a2), lo, hi))
    # the nose's front followed down from there: where it falls (nearly) vertically to the tip, the
    # peak and the vertex can be any row of it, and the tip is taken halfway down it (to its last
    # row less one: chosen with the 3-cell smoothing, which spreads the front by a row; with the
    # 5-cell one, less its two rows gave 57 cross-validated refusals of faces on the tuning
    # population with the camera spread where less one gave 44, of 1,260)
    end = _front_end(prof, round(vertex), TIP_FRONT_DROP)
    out[2] = img.row_z(vertex + max(0.0, end - 1.0 - vertex) / 2.0)
    return out


def _front_end(prof: FloatArray, tip: int, drop: float) -> int:
    """The lowest row of the nose's front below row ``tip``: the profile followed down for as long
    as it has a reading and stays within ``drop`` (m) of its highest value from ``tip`` on
    (``tip`` itself when it has no reading)."""
    top = float(prof[tip])
    end = tip
    if not math.isfinite(top):
        return tip
    for r in range(tip + 1, len(prof)):
        v = float(prof[r])
        if not math.isfinite(v) or v < top - drop:
            break
        top = max(top, v)
        end = r
    return end


def _plausible(x: float, high: float) -> float:
    """A nose height in [-0.05, high] m; beyond ``high`` it is no nose but an edge of the cloud."""
    if not np.isfinite(x):
        return -0.05
    return float(max(x, -0.05)) if x <= high else -0.01


def _ncc_at(
    depth: FloatArray, q: int, template: FloatArray, tip_row0: int, tip: int, *, detrend: bool = False
) -> float:
    """The template NCC with the tip at row ``tip`` of the axis (half-column q) of ``depth``: the
    range image smoothed and its isolated empty cells filled (:func:`_smoothed`), so that a sparse
    image (a 640 x 480 stereo or time-of-flight camera leaves a third of the 3 mm cells of a head
    at 1 m empty) is matched as a dense one; ``template`` is smoothed alike. With ``detrend``, the
    NCC of what stands out of the best quadratic surface through the window (fitted to the window
    and to the template alike, over the cells valid in the window): the relief of the nose ridge and
    the eye sockets alone. The plain NCC is high on any convex patch (the template is a nose on a
    face curving back, and the back of a head curves back too); the relief's is not."""
    from knitcap.head.symmetry import _masked_ncc

    th, tw = template.shape
    # the image padded with empty cells, so that a window reaching past its edge (a tip near the
    # bottom of a head cut under the nose, an axis near the side of a turned head) is judged on the
    # cells it has: _masked_ncc asks for 60 % of them
    padded = np.pad(depth, ((th, th), (tw + 1, tw + 1)), constant_values=np.nan)
    c0 = q // 2 - tw // 2 + tw + 1
    r0 = tip - tip_row0 + th
    if c0 < 0 or c0 + tw + 1 > padded.shape[1] or r0 < 0 or r0 + th > padded.shape[0]:
        return -1.0
    win = padded[r0 : r0 + th, c0 : c0 + tw]
    if q % 2:  # an axis between two columns: the mean of the two placements where they have a reading
        win = _finite_mean(np.stack([win, padded[r0 : r0 + th, c0 + 1 : c0 + 1 + tw]]), axis=0)
    if detrend:
        win, template = _relief(win, template)
    return float(_masked_ncc(win[None], template)[0])


def _relief(win: FloatArray, template: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The residuals of ``win`` and ``template`` from their least-squares quadratic surfaces in
    (row, column), fitted over the cells valid in ``win`` (NaN stays NaN)."""
    ok = np.isfinite(win)
    rr, cc = np.mgrid[0 : win.shape[0], 0 : win.shape[1]].astype(float)
    rr, cc = rr / win.shape[0] - 0.5, cc / win.shape[1] - 0.5
    basis = np.stack([np.ones_like(rr), rr, cc, rr * rr, cc * cc, rr * cc], axis=-1)
    if ok.sum() < 2 * basis.shape[-1]:
        return win, template
    a = basis[ok]
    coef, *_ = np.linalg.lstsq(a, np.stack([win[ok], template[ok]], axis=1), rcond=None)
    fit = basis @ coef
    return win - fit[..., 0], template - fit[..., 1]


# ---------------------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class FaceModel:
    """Standardisation, logistic weights of the ranking model, the Platt map and the thresholds."""

    mean: FloatArray
    scale: FloatArray
    weights: FloatArray
    bias: float
    platt: tuple[float, float]
    min_confidence: float
    meta: dict[str, Any]
    quadratic: bool = True
    expanded_mean: FloatArray | None = None
    expanded_scale: FloatArray | None = None
    clip_low: FloatArray | None = None
    clip_high: FloatArray | None = None

    def features(self, x: ArrayLike) -> FloatArray:
        """The model's inputs: the cues clipped to the range the model was fitted on
        (``clip_low``, ``clip_high``: a quadratic score extrapolates without bound beyond it, and
        had scored a turned-away head's neck 1.00 for a tip 28 cm under the crown; the fit's
        quantiles, :data:`knitcap.studies.head_fit.calibrate.CLIP_QUANTILE`), standardised,
        and with ``quadratic`` their squares and pairwise products (standardised again), so that the
        score can weigh cues jointly."""
        x = np.atleast_2d(np.asarray(x, float))
        if self.clip_low is not None and self.clip_high is not None:
            x = np.clip(x, self.clip_low, self.clip_high)
        z = (x - self.mean) / self.scale
        if not self.quadratic:
            return z
        q = quadratic_features(z)
        return (q - self.expanded_mean) / self.expanded_scale

    def logit(self, x: ArrayLike) -> FloatArray:
        return self.features(x) @ self.weights + self.bias

    def confidence(self, logit: ArrayLike) -> FloatArray:
        a, b = self.platt
        return 1.0 / (1.0 + np.exp(-(a * np.asarray(logit, float) + b)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": "knitcap.face-model/1",
            "cues": list(CUES),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "weights": self.weights.tolist(),
            "bias": self.bias,
            "platt": list(self.platt),
            "min_confidence": self.min_confidence,
            "quadratic": self.quadratic,
            "expanded_mean": None if self.expanded_mean is None else self.expanded_mean.tolist(),
            "expanded_scale": None if self.expanded_scale is None else self.expanded_scale.tolist(),
            "clip_low": None if self.clip_low is None else self.clip_low.tolist(),
            "clip_high": None if self.clip_high is None else self.clip_high.tolist(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FaceModel:
        if d.get("schema") != "knitcap.face-model/1" or list(d.get("cues", [])) != list(CUES):
            raise KnitcapError("face model: not a knitcap.face-model/1 with this version's cues")
        return cls(
            mean=np.asarray(d["mean"], float),
            scale=np.asarray(d["scale"], float),
            weights=np.asarray(d["weights"], float),
            bias=float(d["bias"]),
            platt=(float(d["platt"][0]), float(d["platt"][1])),
            min_confidence=float(d["min_confidence"]),
            meta=dict(d.get("meta", {})),
            quadratic=bool(d.get("quadratic", False)),
            expanded_mean=None if d.get("expanded_mean") is None else np.asarray(d["expanded_mean"], float),
            expanded_scale=None
            if d.get("expanded_scale") is None
            else np.asarray(d["expanded_scale"], float),
            clip_low=None if d.get("clip_low") is None else np.asarray(d["clip_low"], float),
            clip_high=None if d.get("clip_high") is None else np.asarray(d["clip_high"], float),
        )


def quadratic_features(z: FloatArray) -> FloatArray:
    """z (n, k) with its squares and pairwise products appended: (n, k + k + k (k - 1) / 2)."""
    k = z.shape[1]
    i, j = np.triu_indices(k, 1)
    return np.hstack([z, z * z, z[:, i] * z[:, j]])


@cache
def default_face_model() -> FaceModel:
    """The model shipped in ``face_model.json`` (fitted on the tuning population)."""
    return FaceModel.from_dict(json.loads(MODEL_PATH.read_text(encoding="utf-8")))


# ---------------------------------------------------------------------------------------- find
def head_breadth_axis(
    points: ArrayLike, viewpoint: ArrayLike | None, *, top: float = BREADTH_TOP
) -> float | None:
    """The horizontal direction (radians, modulo pi) of the head's breadth, its short horizontal
    axis, read off the head points (fitting frame, +z up) within ``top`` of the top of the head:
    the algebraic least-squares quadric with a vertical axis, a x^2 + b y^2 + c z^2 + d xy + e x + f y
    + g z + h = 0 (the unit coefficient vector of least squared residual, on centred and scaled
    coordinates), whose horizontal section's short axis it returns. None where it cannot be told: no
    camera known or one less than :data:`BREADTH_MIN_ELEVATION_DEG` above the top (the top is not
    seen), too few points, a section that is not an ellipse, or one rounder than
    :data:`BREADTH_MAX_SECTION`. A human head is 0.70-0.90 as broad as it is long (the cephalic
    index); the face's symmetry plane lies across the breadth."""
    if viewpoint is None:
        return None
    p = np.asarray(points, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 200:
        return None
    z_top = float(np.quantile(p[:, 2], 0.995))
    cap = p[p[:, 2] > z_top - top]
    if len(cap) < 200:
        return None
    vp = np.asarray(viewpoint, float)
    centre = cap.mean(axis=0)
    elevation = math.degrees(math.atan2(vp[2] - z_top, float(np.linalg.norm(vp[:2] - centre[:2]))))
    if elevation < BREADTH_MIN_ELEVATION_DEG:
        return None
    cap = cap[:: max(1, len(cap) // 2000)]
    x, y, zz = ((cap - centre) / 0.1).T
    design = np.stack([x * x, y * y, zz * zz, x * y, x, y, zz, np.ones_like(x)], axis=1)
    # the smallest eigenvector of the 8 x 8 scatter matrix (the design's smallest right singular
    # vector); the scatter by einsum, not by BLAS: a threaded BLAS call leaves its worker threads
    # spinning, which cost the rest of the fit 0.1 s of another core's CPU time (the benchmark)
    q = np.linalg.eigh(np.einsum("ni,nj->ij", design, design))[1][:, 0]
    form = np.array([[q[0], q[3] / 2.0], [q[3] / 2.0, q[1]]]) * np.sign(q[0] + q[1])
    lam, vec = np.linalg.eigh(form)
    if not (lam[0] > 0 and lam[1] > 0) or math.sqrt(lam[0] / lam[1]) > BREADTH_MAX_SECTION:
        return None
    u = vec[:, 1]  # the larger eigenvalue: the section's short axis
    return math.atan2(u[1], u[0]) % math.pi


def breadth_deviation_deg(phi: float, breadth: float | None) -> float:
    """The angle (degrees, 0-90) between the normal of a symmetry plane whose face looks along
    (cos phi, sin phi) and the breadth axis ``breadth`` (radians); NaN when ``breadth`` is None."""
    if breadth is None:
        return math.nan
    d = (phi + math.pi / 2.0 - breadth) % math.pi
    return math.degrees(min(d, math.pi - d))


def face_candidates(
    points: ArrayLike,
    viewpoint: ArrayLike | None,
    *,
    face_toward: ArrayLike | None = None,
    search_deg: float = 100.0,
    n_minima: int = 8,
    cell: float = 0.003,
) -> list[FaceCandidate]:
    """Every candidate axis with its cues. ``viewpoint`` None: no camera known (all directions
    searched, no prior); ``face_toward``: a known face direction (search +-35 degrees about it)."""
    p = np.asarray(points, float)
    m = p.mean(axis=0)
    if face_toward is not None:
        d = np.asarray(face_toward, float)
        toward = m + np.array([d[0], d[1], 0.0]) / max(float(np.linalg.norm(d[:2])), 1e-12)
        if np.linalg.norm(d[:2]) < 1e-9:
            raise KnitcapError(
                "--face-toward must have a horizontal component (the face looks sideways, not up)"
            )
        search = 35.0
    elif viewpoint is not None:
        toward, search = np.asarray(viewpoint, float), search_deg
    else:
        toward, search = m + np.array([1.0, 0.0, 0.0]), 180.0
    axes = symmetry_candidates(p, toward, search_deg=search, cell=cell, n_minima=n_minima)
    template = nose_template(cell)
    prior = toward if (face_toward is not None or viewpoint is not None) else None
    row0 = template_tip_row(cell)
    # the user's face direction stands: the breadth gate judges only the camera's own view
    breadth = head_breadth_axis(p, viewpoint) if face_toward is None else None
    out = []
    for a in axes:
        dev = breadth_deviation_deg(a.phi, breadth)
        c = replace(axis_cues(p, a, prior, template, row0), breadth_deg=dev)
        out.append(c)
        # the template's tip as a second hypothesis where it is not the profile's: a large nose's
        # ridge stands nearly as high 3 cm above the tip as the tip does, and the profile's most
        # prominent peak is then another one (a lip, the chin)
        if c.paper_row >= 0 and abs(c.paper_row - c.tip_row) * cell > TIP_HYPOTHESIS_APART:
            out.append(replace(axis_cues(p, a, prior, template, row0, tip_row=c.paper_row), breadth_deg=dev))
    return out


def has_nose(ridge: ArrayLike, breadth_deg: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Which candidates may be the face, by their ``ridge`` cues: a tip standing out of the surface
    beside it (:data:`MIN_RIDGE`); with ``breadth_deg``, also a symmetry plane across the head's
    breadth (:data:`BREADTH_GATE_DEG`; NaN: not judged)."""
    ok = np.asarray(ridge, float) > MIN_RIDGE
    if breadth_deg is not None:
        ok &= ~(np.asarray(breadth_deg, float) > BREADTH_GATE_DEG)
    return ok


def choose_candidate(
    logits: ArrayLike,
    ridge: ArrayLike,
    paper_ncc: ArrayLike,
    model: FaceModel,
    breadth_deg: ArrayLike | None = None,
) -> tuple[int, str, FloatArray]:
    """The decision of :func:`find_face` among one frame's candidates, from their model scores,
    ridge cues, template NCCs and (optionally) breadth deviations: the index chosen (-1 when no
    candidate may be the face, :func:`has_nose`), how
    (``"paper"`` or ``"evidence"``) and every candidate's confidence (0 without a nose). The
    paper's candidate is the best template NCC (of its axis's two tip hypotheses, the better
    ranked); it is chosen when it has a nose, an NCC of at least :data:`PAPER_MIN_NCC` and the
    confidence the model asks for; otherwise the best-ranked candidate with a nose. Whether the
    choice is then accepted (its confidence, its angle) is the caller's."""
    lg = np.asarray(logits, float)
    ncc = np.asarray(paper_ncc, float)
    nosed = has_nose(ridge, breadth_deg)
    conf = np.where(nosed, model.confidence(np.where(nosed, lg, 0.0)), 0.0)
    if not np.any(nosed):
        return -1, "evidence", conf
    best = int(np.argmax(np.where(nosed, lg, -np.inf)))
    paper = int(np.lexsort((np.where(nosed, lg, -1e300), ncc))[-1])
    if nosed[paper] and ncc[paper] >= PAPER_MIN_NCC and conf[paper] >= model.min_confidence:
        return paper, "paper", conf
    return best, "evidence", conf


def foremost_tip(chosen: int, axis_keys: ArrayLike, forward: ArrayLike, ridge: ArrayLike) -> int:
    """The candidate whose nose tip the face takes once candidate ``chosen`` is chosen: of the
    hypotheses on the same axis (equal ``axis_keys``) that have a nose (:func:`has_nose` on
    ``ridge``), the one whose profile stands furthest forward at its tip (``forward``, m), where
    that is more than :data:`TIP_FORWARD_MARGIN` in front of the chosen one's; else ``chosen``.
    ``axis_keys``: per candidate a number or a row of numbers naming its axis."""
    fw = np.asarray(forward, float)
    keys = np.asarray(axis_keys, float).reshape(len(fw), -1)
    ok = np.all(keys == keys[chosen], axis=1) & has_nose(ridge) & np.isfinite(fw)
    ok[chosen] = False
    base = fw[chosen] if np.isfinite(fw[chosen]) else -np.inf
    ok &= fw > base + TIP_FORWARD_MARGIN
    if not np.any(ok):
        return chosen
    return int(np.flatnonzero(ok)[np.argmax(fw[ok])])


def find_face(
    points: ArrayLike,
    viewpoint: ArrayLike | None,
    *,
    face_toward: ArrayLike | None = None,
    model: FaceModel | None = None,
    max_face_angle_deg: float = MAX_FACE_ANGLE_DEG,
    mirror: bool = True,
) -> FaceResult:
    """Find the face of the head points (fitting frame, +z up) seen from ``viewpoint`` (see the
    module docstring); raises a one-line :class:`KnitcapError` that says why when it refuses.
    ``mirror``: refine the chosen face's symmetry plane by mirroring its points, and read its nose
    tip off the refined axis (:mod:`knitcap.head.mirror`; the decision is made before it)."""
    fm = default_face_model() if model is None else model
    p = np.asarray(points, float)
    cands = face_candidates(p, viewpoint, face_toward=face_toward)
    chosen, method, conf = choose_candidate(
        fm.logit(np.stack([c.vector() for c in cands])),
        [c.cues["ridge"] for c in cands],
        [c.paper_ncc for c in cands],
        fm,
        [c.breadth_deg for c in cands],
    )
    if chosen < 0 and np.any(has_nose([c.cues["ridge"] for c in cands])):
        raise KnitcapError(
            "no face toward the camera: the head is turned away (every axis with a nose-like tip has its "
            f"plane more than {BREADTH_GATE_DEG:.0f} degrees from across the head's breadth, seen on the "
            "top of the head: an ear or a cheek; if the face is visible, give --face-toward X,Y,Z)"
        )
    if chosen < 0:
        if face_toward is not None:
            raise KnitcapError(
                "no face in the given --face-toward direction: on no symmetry axis within 35 degrees of it "
                "does anything stand out of the surface beside it like a nose (is the nose in the data?)"
            )
        raise KnitcapError(
            "no face toward the camera: the head is turned away or its nose is not in the data (on no "
            "symmetry axis does anything stand out of the surface beside it like a nose; if the face is "
            "visible, give --face-toward X,Y,Z)"
        )
    c = cands[chosen]
    confidence = float(conf[chosen])
    ref = None
    if face_toward is not None:
        ref = p.mean(axis=0) + np.asarray(face_toward, float)
    elif viewpoint is not None:
        ref = np.asarray(viewpoint, float)
    angle = 0.0 if ref is None else face_angle_deg(c.axis.d, ref, p.mean(axis=0))
    if confidence < fm.min_confidence:
        if face_toward is None:
            raise KnitcapError(
                f"no face toward the camera: the head is turned away or its face is not in the data (the "
                f"best face candidate has confidence {confidence:.2f} < {fm.min_confidence:.2f}, "
                f"{angle:.0f} degrees from the camera; if the face is visible, give --face-toward X,Y,Z)"
            )
        # the user's word that the face looks that way: the best candidate about it is taken below
        # the threshold too (its confidence is reported)
        method = "toward"
    if face_toward is None and viewpoint is not None and angle > max_face_angle_deg:
        raise KnitcapError(
            f"the head is turned away: its face looks {angle:.0f} degrees away from the camera "
            f"(more than {max_face_angle_deg:.0f}; confidence {confidence:.2f})"
        )
    tip = foremost_tip(
        chosen,
        [(k.axis.q, k.axis.phi) for k in cands],
        [k.forward for k in cands],
        [k.cues["ridge"] for k in cands],
    )
    tip_row = cands[tip].tip_row
    if tip != chosen:
        nose = cands[tip].nose_tip
    elif method == "paper":
        # the paper's axis and nose; the nose refined to the profile's tip on that axis where the
        # two agree (the template's row is the best match of a whole window, not the tip itself)
        nose = nose_on_axis(p, c.axis, c.paper_row)
        if np.linalg.norm(c.nose_tip - nose) <= PAPER_TIP_AGREE:
            nose = c.nose_tip
        else:
            tip_row = c.paper_row
    else:
        nose = c.nose_tip
    axis = c.axis
    plane = None
    if mirror:
        axis, nose, plane = _mirrored_axis(p, axis, nose, tip_row, viewpoint)
    point = axis.image.center + axis.s_axis * axis.e
    point[2] = nose[2]
    sym = SymmetryResult(
        nose_tip=nose,
        plane_point=point,
        normal=-axis.e,
        v=axis.d,
        phi=axis.phi,
        measure=axis.measure,
        ncc=float(c.paper_ncc),
        n_candidates=len(cands),
    )
    return FaceResult(sym, confidence, method, angle, cands, conf, chosen, plane)


def _mirrored_axis(
    points: FloatArray, axis: AxisCandidate, nose: FloatArray, tip_row: int, viewpoint: ArrayLike | None
) -> tuple[AxisCandidate, FloatArray, dict[str, float | int | None] | None]:
    """The chosen axis with its plane refined by mirroring (:mod:`knitcap.head.mirror`), and the
    nose tip read off the refined axis's profile as :func:`axis_cues` reads it (the profile's
    highest row within :data:`MIRROR_TIP_ROWS` of ``tip_row``, then :func:`_profile_tip`), or, where
    that profile has no reading at ``tip_row``, ``nose`` moved onto the refined plane; the axis and
    ``nose`` unchanged where the plane did not move. Also the refinement's record."""
    from knitcap.head.mirror import refine_symmetry_plane
    from knitcap.head.symmetry import range_image, symmetry_measure

    plane = refine_symmetry_plane(points, nose, axis.phi, viewpoint=viewpoint)
    record = plane.to_dict(axis.phi)
    if plane.n_points == 0 or (plane.phi == axis.phi and plane.offset == 0.0):
        return axis, nose, record
    old = axis.image
    img = range_image(points, plane.phi, center=old.center, cell=old.cell, half_width=-old.s0)
    e = np.array([-math.sin(plane.phi), math.cos(plane.phi), 0.0])
    s_centre = float((nose - old.center) @ e) + plane.offset  # the plane's offset from the centre
    # half-column q lies at s0 + (q / 2 + 1/2) cell (AxisCandidate.s_axis)
    q = round(2.0 * ((s_centre - img.s0) / img.cell - 0.5))
    measure = float(symmetry_measure(img.depth, [q])[0])
    refined = AxisCandidate(measure, plane.phi, q, img)
    prof = _profile(img, q, _smoothed(img.depth))
    if not (0 <= tip_row < len(prof) and np.isfinite(prof[tip_row])):
        # no reading on the refined axis at the tip's row (the nose in a hole, a shadow): the tip
        # keeps its height and moves onto the refined plane (the profile's readings nearest the
        # hole are its edge, not the tip)
        return refined, nose + plane.offset * e, record
    rows = np.arange(max(0, tip_row - MIRROR_TIP_ROWS), min(len(prof), tip_row + MIRROR_TIP_ROWS + 1))
    vals = prof[rows]
    peak = int(rows[np.nanargmax(vals)])
    try:
        point = nose_on_axis(points, refined, peak)
    except KnitcapError:
        point = nose + plane.offset * e
    return refined, _profile_tip(img, refined, prof, peak, point), record
