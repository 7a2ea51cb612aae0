"""Finding the face by evidence (issue 14, item 1): the confidence, the refusals, --face-toward,
and the model's fitting maths against independent computations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import knitcap.head.face as face_mod
from knitcap.errors import KnitcapError
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.face import CUES, MIN_RIDGE, default_face_model, face_candidates, find_face
from knitcap.head.mannequin import MannequinShape, mannequin_mesh
from knitcap.head.scene import render_scene
from knitcap.head.segment import segment_head
from knitcap.studies.head_fit.calibrate import choose_threshold, fit_logistic


@pytest.fixture(scope="module")
def mannequin():
    return mannequin_mesh(table=True)


@pytest.fixture(scope="module")
def smooth_mannequin():
    """A head unlike the template: a blunt, short nose (12 mm, twice as wide), a receding face."""
    shape = MannequinShape(nose_protrusion=0.012, nose_width=1.7, face_depth=-0.01, chin=0.004)
    return mannequin_mesh(table=True, shape=shape, subdivisions=5)


def _head_points(mesh, yaw, seed, sensor="kinect1"):
    f = render_scene(mesh, yaw_deg=yaw, seed=seed, sensor=sensor).frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    return pc.points[segment_head(pc.points, pc.viewpoint).head_index], pc.viewpoint, f


def _true_direction(frame):
    return frame.mesh2world[:3, :3] @ np.array([0.0, 1.0, 0.0])


@pytest.mark.parametrize(("yaw", "sensor"), [(0.0, "kinect1"), (22.0, "d435"), (-18.0, "kinect2")])
def test_faces_are_found_with_a_high_confidence(mannequin, yaw, sensor):
    pts, vp, f = _head_points(mannequin, yaw, 3, sensor)
    face = find_face(pts, vp)
    assert face.confidence > 0.8
    v = face.symmetry.v
    assert math.degrees(math.acos(np.clip(v @ _true_direction(f), -1, 1))) < 5.0
    nose_true = f.mesh2world[:3, :3] @ np.array([0.0, 0.112, -0.035]) + f.mesh2world[:3, 3]
    assert np.linalg.norm(face.symmetry.nose_tip - nose_true) < 0.01


def test_a_face_unlike_the_template_is_found_by_the_other_cues(smooth_mannequin):
    pts, vp, f = _head_points(smooth_mannequin, 12.0, 5)
    face = find_face(pts, vp)
    assert face.confidence > 0.5
    assert math.degrees(math.acos(np.clip(face.symmetry.v @ _true_direction(f), -1, 1))) < 5.0


@pytest.mark.parametrize("yaw", [100.0, 180.0, -135.0])
def test_heads_turned_away_are_refused_saying_so(mannequin, yaw):
    pts, vp, _ = _head_points(mannequin, yaw, 2)
    with pytest.raises(KnitcapError, match="turned away") as err:
        find_face(pts, vp)
    assert "\n" not in str(err.value)


def test_face_toward_searches_around_the_given_direction(mannequin):
    pts, vp, f = _head_points(mannequin, 35.0, 4)
    truth = _true_direction(f)
    face = find_face(pts, vp, face_toward=truth)
    assert math.degrees(math.acos(np.clip(face.symmetry.v @ truth, -1, 1))) < 5.0
    assert face.angle_deg < 10.0  # measured from the given direction, not the camera
    with pytest.raises(KnitcapError, match="horizontal"):
        find_face(pts, vp, face_toward=[0.0, 0.0, 1.0])


def test_candidates_carry_every_cue(mannequin):
    pts, vp, _ = _head_points(mannequin, 0.0, 1)
    cands = face_candidates(pts, vp)
    assert len(cands) >= 2
    for c in cands:
        assert set(c.cues) == set(CUES) and np.all(np.isfinite(c.vector()))


def test_the_packaged_model_was_fitted_on_the_tuning_population():
    m = default_face_model()
    assert m.meta.get("population") == "tuning" and m.meta.get("frames", 0) >= 100
    assert 0.0 < m.min_confidence < 1.0 and m.platt[0] > 0


def test_logistic_fit_satisfies_its_optimality_condition():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3))
    y = (x @ [1.5, -2.0, 0.5] + 0.3 + rng.logistic(size=300) > 0).astype(float)
    w, b = fit_logistic(x, y, l2=0.7)
    p = 1.0 / (1.0 + np.exp(-(x @ w + b)))
    np.testing.assert_allclose(x.T @ (p - y) + 0.7 * w, 0.0, atol=1e-3)  # the gradient vanishes
    assert abs(np.sum(p - y)) < 1e-3
    # and against scipy's general optimiser on the same objective
    from scipy.optimize import minimize

    def obj(t):
        z = x @ t[:3] + t[3]
        return np.sum(np.logaddexp(0, z) - y * z) + 0.35 * t[:3] @ t[:3]

    ref = minimize(
        obj, np.zeros(4), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 20000}
    )
    np.testing.assert_allclose(np.append(w, b), ref.x, atol=1e-3)


def test_threshold_separates_when_it_can():
    assert choose_threshold(np.array([0.8, 0.9]), np.array([0.1, 0.3])) == pytest.approx(0.55)
    t = choose_threshold(np.array([0.2, 0.8, 0.9]), np.array([0.1, 0.3]))
    assert t > 0.3  # a missed refusal costs twice a refused face


def test_relief_removes_any_quadratic_surface():
    """The relief NCC is blind to the convex curve every head has: a quadratic bowl added to a
    window (or to the template) changes nothing, and a bowl alone has no relief to match."""
    from knitcap.head.face import _relief
    from knitcap.head.symmetry import _masked_ncc, nose_template

    rng = np.random.default_rng(3)
    t = nose_template()
    rr, cc = np.mgrid[0 : t.shape[0], 0 : t.shape[1]].astype(float)
    bowl = 0.004 * rr - 0.002 * cc - 3e-4 * (rr - 8) ** 2 - 2e-4 * (cc - 12) ** 2 + 1e-5 * rr * cc
    win = t + 0.3 * bowl + rng.normal(0.0, 1e-4, t.shape)
    win[rng.uniform(size=t.shape) < 0.2] = np.nan  # empty cells
    a = _masked_ncc(_relief(win, t)[0][None], _relief(win, t)[1])[0]
    b = _masked_ncc(_relief(win + bowl, t + 2 * bowl)[0][None], _relief(win + bowl, t + 2 * bowl)[1])[0]
    assert a == pytest.approx(b, abs=1e-9) and a > 0.95
    res, _ = _relief(bowl.copy(), t)
    np.testing.assert_allclose(res, 0.0, atol=1e-12)
    # the plain NCC of the bowl with the template is high: the reason for the relief cue
    assert _masked_ncc(bowl[None], t)[0] > 0.3


@pytest.mark.parametrize("sensor", ["kinect1", "d435"])
def test_the_relief_cue_tells_a_face_from_the_back_of_a_head(mannequin, sensor):
    pts, vp, f = _head_points(mannequin, 8.0, 6, sensor)
    truth = _true_direction(f)
    right = [c for c in face_candidates(pts, vp) if c.axis.d @ truth > math.cos(math.radians(8))]
    assert right and max(c.cues["relief"] for c in right) > 0.6
    pts, vp, f = _head_points(mannequin, 180.0, 6, sensor)
    assert max(c.cues["relief"] for c in face_candidates(pts, vp)) < 0.45


def test_the_profile_tip_stays_within_a_row_of_a_rounded_noisy_tip():
    """A nose profile rising slowly from the bridge and falling under a rounded tip, with noise of
    0.5 and 1.5 mm a row (the smoothed profile's own is 0.2-0.5 mm about the nose ridge on the
    tuning population): the tip read off the profile (:func:`knitcap.head.face._profile_tip`: the
    parabola's vertex, moved halfway down the front where the profile goes on within
    TIP_FRONT_DROP below it) stays on the axis, at the profile's depth, and within a row (3 mm) of
    the true tip on average. (The rule's gain is on noses whose front falls nearly vertically to the
    tip: the rendered test below.)"""
    from knitcap.head.face import _profile_tip
    from knitcap.head.symmetry import AxisCandidate, RangeImage

    cell, n = 0.003, 80
    tip_true = 40
    t = (np.arange(n) - tip_true) * cell  # metres below the tip
    shape = np.where(t < 0, 0.02 + t * 0.02 / 0.036 - 2.0 * t**2, 0.02 - 60.0 * t**2)
    img = RangeImage(np.zeros((n, 3)), np.zeros((n, 3), dtype=np.intp), 0.0, np.zeros(3), cell, -cell, 0.0)
    cand = AxisCandidate(0.1, 0.0, 3, img)  # axis through column 1 (s = 0)
    rng = np.random.default_rng(0)
    for sigma in (0.0005, 0.0015):
        err = []
        for _ in range(200):
            prof = shape + rng.normal(0.0, sigma, n)
            tip = int(np.argmax(prof))
            got = _profile_tip(img, cand, prof, tip, np.zeros(3))
            err.append(abs(got[2] - img.row_z(tip_true)))
            assert got[0] == pytest.approx(float(prof[tip]))  # on the axis, at the profile's depth
        assert np.mean(err) < cell


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.one_of(st.floats(-0.01, 0.01), st.just(math.nan)), min_size=1, max_size=12),
    st.floats(0.0005, 0.005),
)
def test_the_nose_front_ends_where_a_brute_force_reading_of_its_definition_does(vals, drop):
    """_front_end against its definition, checked row by row: the last row r from the tip on such
    that every row from the tip to r has a reading and none lies more than ``drop`` below the
    highest of the rows before and at it."""
    from knitcap.head.face import _front_end

    prof = np.array(vals, float)
    want = 0
    if math.isfinite(prof[0]):
        for r in range(1, len(prof)):
            seg = prof[: r + 1]
            if np.all(np.isfinite(seg)) and all(seg[j] >= seg[: j + 1].max() - drop for j in range(1, r + 1)):
                want = r
            else:
                break
    assert _front_end(prof, 0, drop) == want


#: A blunt, wide nose whose front falls nearly vertically to its tip (the report population's rm17 of
#: seed 2, whose nose was found 10-12 mm too high before the front rule).
FLAT_FRONT = MannequinShape(
    semi_axes=(0.0701, 0.0998, 0.0929),
    nose_protrusion=0.0113,
    nose_width=1.44,
    face_depth=-0.0103,
    chin=0.011,
)


@pytest.fixture(scope="module")
def flat_front_mannequin():
    return mannequin_mesh(table=True, shape=FLAT_FRONT, subdivisions=5)


@pytest.mark.parametrize(("mirror", "worst", "mean"), [(False, 0.0055, 0.0035), (True, 0.006, 0.004)])
def test_a_flat_fronted_nose_is_found_at_its_tip_not_up_its_front(flat_front_mannequin, mirror, worst, mean):
    """Rendered with noise by the structured-light and time-of-flight models at three yaws: on the
    chosen axis (``mirror=False``) the tip found lies within 5.5 mm in height of the mesh's foremost
    vertex on the face's mid-plane on every frame and within 3.5 mm on average (before the front
    rule: 2-8 mm too high, 5.2 mm on average; measured with it: 5.1 and 3.1 mm). Read again on the
    plane turned by mirroring (the default), within 6 and 4 mm (measured: 5.6 and 3.5 mm; the
    turned plane's profile is another column of the range image)."""
    mesh = mannequin_mesh(table=False, shape=FLAT_FRONT, subdivisions=5)
    v = np.asarray(mesh.vertices)
    mid = v[np.abs(v[:, 0]) < 0.004]
    tip0 = mid[np.argmax(mid[:, 1])]
    up = []
    for sensor in ("kinect1", "kinect2"):
        for yaw, seed in ((0.0, 1), (-15.0, 2), (15.0, 3)):
            pts, vp, f = _head_points(flat_front_mannequin, yaw, seed, sensor)
            face = find_face(pts, vp, mirror=mirror)
            tip = f.mesh2world[:3, :3] @ tip0 + f.mesh2world[:3, 3]
            assert np.linalg.norm(face.symmetry.nose_tip - tip) < 0.01
            up.append(face.symmetry.nose_tip[2] - tip[2])
    up = np.abs(up)
    assert np.all(up < worst), up
    assert np.mean(up) < mean, up


def _with_ridge(cands, ridges):
    return [dataclasses.replace(c, cues={**c.cues, "ridge": r}) for c, r in zip(cands, ridges, strict=True)]


def test_a_candidate_with_nothing_standing_out_is_never_the_face(mannequin, monkeypatch):
    """The ridge gate (MIN_RIDGE): the model's favourite, its ridge set flat, loses to the others;
    with every ridge flat the head is refused, saying why, whatever the model scores."""
    pts, vp, _ = _head_points(mannequin, 0.0, 3)
    cands = face_candidates(pts, vp)
    fm = default_face_model()
    logits = fm.logit(np.stack([c.vector() for c in cands]))
    top = int(np.argmax(logits))
    flat = [c.cues["ridge"] if i != top else MIN_RIDGE for i, c in enumerate(cands)]
    monkeypatch.setattr(face_mod, "face_candidates", lambda *a, **k: _with_ridge(cands, flat))
    face = find_face(pts, vp)
    assert face.chosen >= 0 and face.chosen != top
    assert face.scores[top] == 0.0
    monkeypatch.setattr(face_mod, "face_candidates", lambda *a, **k: _with_ridge(cands, [-0.01] * len(cands)))
    with pytest.raises(KnitcapError, match="stand out of the surface beside it"):
        find_face(pts, vp)


def _synthetic_rows(n_heads: int, seed: int) -> list[dict]:
    """Candidate rows of ``n_heads`` heads (3 face and 1 turned-away frames, 4 candidates each): the
    right candidate of a face stands out (a nose, a ridge, a relief), every other one does not."""
    rng = np.random.default_rng(seed)
    rows = []
    for h in range(n_heads):
        for pl in range(4):
            away = pl == 3
            right_k = -1 if away else int(rng.integers(4))
            for k in range(4):
                face = k == right_k
                cues = {c: float(rng.normal(0.0, 0.01)) for c in CUES}
                cues.update(
                    ridge=(0.012 if face else 0.002) + float(rng.normal(0, 0.001)),
                    prominence=(0.01 if face else 0.0) + float(rng.normal(0, 0.001)),
                    relief=(0.8 if face else 0.05) + float(rng.normal(0, 0.05)),
                    angle=0.01,
                )
                rows.append(
                    {
                        "subject": f"h{h:02d}",
                        "sensor": "s",
                        "placement": pl,
                        "away": away,
                        "yaw_deg": 100.0 if away else 5.0,
                        "right": face,
                        "paper_ncc": 0.9 if face else 0.5,
                        **cues,
                    }
                )
    return rows


def test_cross_validation_decides_held_out_heads_as_find_face_would():
    """On cues that separate faces from the rest, the held-out heads' faces are all found and
    every turned-away head is refused; a model that accepts everything accepts every turned-away
    head that has a candidate with a ridge (the gate still refuses the others), counted by hand."""
    from knitcap.studies.head_fit.calibrate import cross_validate, decide_frames, fit_face_model

    rows = _synthetic_rows(8, 1)
    cv = cross_validate(rows)
    assert cv["faces"] == 24 and cv["away"] == 8
    assert cv["faces_refused"] == 0 and cv["faces_wrong"] == 0 and cv["away_accepted"] == 0
    model = dataclasses.replace(fit_face_model(rows), min_confidence=0.0)
    for r in rows:  # two turned-away heads without any ridge: the gate refuses them
        if r["away"] and r["subject"] in ("h00", "h01"):
            r["ridge"] = -0.01
    got = decide_frames(model, rows)
    assert got["away_accepted"] == 6 and got["faces_refused"] == 0
    with pytest.raises(ValueError):
        cross_validate(rows[:16])  # one head: nothing to hold out


#: A large, wide nose (29 mm, 1.6 times as wide): its ridge 3 cm above the tip stands nearly as
#: high as the tip, so the profile's most prominent peak is another one.
BIG_NOSE = MannequinShape(nose_protrusion=0.029, nose_width=1.6, face_depth=0.004, chin=0.015)


@pytest.fixture(scope="module")
def big_nose_mannequin():
    return mannequin_mesh(table=True, shape=BIG_NOSE, subdivisions=5)


@pytest.mark.parametrize(("yaw", "seed"), [(5.0, 1), (-12.0, 2), (18.0, 3)])
def test_a_large_wide_nose_is_found_at_the_template_s_tip(big_nose_mannequin, yaw, seed):
    """The template's best row is judged as a second tip hypothesis on every axis: the face is
    found, its direction within 5 degrees and its nose within 10 mm."""
    pts, vp, f = _head_points(big_nose_mannequin, yaw, seed)
    face = find_face(pts, vp)
    assert face.confidence >= default_face_model().min_confidence
    assert math.degrees(math.acos(np.clip(face.symmetry.v @ _true_direction(f), -1, 1))) < 5.0
    tip = big_nose_mannequin_tip(f)
    assert np.linalg.norm(face.symmetry.nose_tip - tip) < 0.01


def big_nose_mannequin_tip(frame):
    """The mesh's nose tip (the frontmost vertex near the face's mid-plane) in the world frame."""
    mesh = mannequin_mesh(table=False, shape=BIG_NOSE, subdivisions=5)
    v = np.asarray(mesh.vertices)
    mid = v[np.abs(v[:, 0]) < 0.004]
    tip = mid[np.argmax(mid[:, 1])]
    return frame.mesh2world[:3, :3] @ tip + frame.mesh2world[:3, 3]


def test_the_decision_rule_by_hand():
    """choose_candidate, the one rule find_face and the calibration's decide_frames share: the
    paper's candidate (best template NCC) when it has a nose, an NCC >= 0.83 and enough
    confidence; else the best-ranked candidate with a nose; none without any nose."""
    from knitcap.head.face import PAPER_MIN_NCC, choose_candidate

    fm = dataclasses.replace(default_face_model(), platt=(1.0, 0.0), min_confidence=0.5)
    logits = np.array([3.0, 1.0, 2.0])  # confidences 0.95, 0.73, 0.88
    ridge = np.array([0.01, 0.01, 0.01])
    k, method, conf = choose_candidate(logits, ridge, [0.5, PAPER_MIN_NCC + 0.01, 0.7], fm)
    assert (k, method) == (1, "paper")
    np.testing.assert_allclose(conf, 1.0 / (1.0 + np.exp(-logits)))
    k, method, _ = choose_candidate(logits, ridge, [0.5, PAPER_MIN_NCC - 0.01, 0.7], fm)
    assert (k, method) == (0, "evidence")  # the paper is not confident: the best-ranked
    k, method, conf = choose_candidate(logits, [-0.01, 0.01, 0.01], [0.5, 0.6, 0.9], fm)
    assert (k, method) == (2, "paper") and conf[0] == 0.0  # the favourite has no nose
    k, method, _ = choose_candidate(logits, [0.01, -0.01, 0.01], [0.5, 0.95, 0.6], fm)
    assert (k, method) == (0, "evidence")  # the paper's candidate has no nose: no paper path
    k, _, conf = choose_candidate(logits, [-0.01] * 3, [0.9] * 3, fm)
    assert k == -1 and np.all(conf == 0.0)


@pytest.mark.parametrize("last", [40, 41, 42])
def test_the_profile_tip_is_never_extrapolated_into_the_shadow_under_the_nose(last):
    """Seen from above, the profile rises to the nose and ends where the nose's underside hides
    the rows below (no reading). A parabola through the band's rows then peaks beyond the last
    row with a reading; the tip's height stays within the rows that have one."""
    from knitcap.head.face import _profile_tip
    from knitcap.head.symmetry import AxisCandidate, RangeImage

    cell, n, tip_true = 0.003, 80, 44
    t = (np.arange(n) - tip_true) * cell
    prof = 0.02 - 8.0 * t**2  # a peak at row 44...
    prof[last + 1 :] = np.nan  # ...hidden: the last reading is at row `last`
    img = RangeImage(np.zeros((n, 3)), np.zeros((n, 3), dtype=np.intp), 0.0, np.zeros(3), cell, -cell, 0.0)
    cand = AxisCandidate(0.1, 0.0, 3, img)
    tip = last - 1  # the row the cues chose (on the filled image) can lie just above the edge
    assert np.sum(np.isfinite(prof[tip - 3 : tip + 4])) >= 5  # enough rows for the parabola
    got = _profile_tip(img, cand, prof, tip, np.zeros(3))
    assert got[2] >= img.row_z(last) - 1e-12  # not below the last row with a reading
    assert got[2] <= img.row_z(tip - 3) + 1e-12


def test_the_nose_tip_is_the_foremost_of_the_chosen_axis_hypotheses_by_hand():
    """foremost_tip, which find_face and decide_frames share: the chosen axis's other hypothesis
    gives the tip only where its profile stands more than TIP_FORWARD_MARGIN further forward and
    it has a nose; hypotheses of other axes, without a nose or without a reading never do."""
    from knitcap.head.face import TIP_FORWARD_MARGIN, foremost_tip

    m = TIP_FORWARD_MARGIN
    axes = [(90, 1.5), (90, 1.5), (91, 1.5), (90, 1.5)]
    ridge = [0.01, 0.01, 0.01, 0.01]
    # candidate 1 (same axis) stands 2 margins further forward: it gives the tip
    assert foremost_tip(0, axes, [0.080, 0.080 + 2 * m, 0.2, np.nan], ridge) == 1
    # within the margin: the chosen one stays
    assert foremost_tip(0, axes, [0.080, 0.080 + 0.9 * m, 0.2, np.nan], ridge) == 0
    # the foremost of several on the same axis
    assert foremost_tip(0, axes, [0.080, 0.080 + 2 * m, 0.2, 0.080 + 3 * m], ridge) == 3
    # a hypothesis without a nose is never taken, however far forward
    assert foremost_tip(0, axes, [0.080, 0.080 + 2 * m, 0.2, np.nan], [0.01, MIN_RIDGE, 0.01, 0.01]) == 0
    # another axis (q 91) is never taken, even far forward; a phi that differs is another axis too
    assert foremost_tip(0, [(90, 1.5), (90, 1.6), (91, 1.5)], [0.08, 0.2, 0.2], ridge[:3]) == 0
    # the chosen one without a reading: any other hypothesis of its axis with one is in front
    assert foremost_tip(0, axes[:2], [np.nan, 0.05], ridge[:2]) == 1
    assert foremost_tip(2, axes, [0.3, 0.3, 0.08, 0.3], ridge) == 2  # alone on its axis
    assert foremost_tip(1, [7, 7, 8], [0.1, 0.09, 0.2], ridge[:3]) == 0  # axis keys as numbers


@pytest.mark.parametrize(
    ("dr", "dc", "valid"),
    [(0, 0, True), (5, 0, True), (0, 6, True), (9, 0, True), (15, 0, False), (0, 14, False)],
)
def test_the_cue_ncc_is_judged_on_the_cells_a_window_has_past_the_image_edge(dr, dc, valid):
    """The template pasted into an image so that its window reaches ``dr`` rows past the bottom
    and ``dc`` columns past the right edge: with at least 60 % of the cells inside, the cue NCC is
    the correlation of the cells inside (computed here with np.corrcoef), 1 for the template
    itself; with fewer it is -1 (no evidence), as the window wholly inside is judged."""
    from knitcap.head.face import _ncc_at
    from knitcap.head.symmetry import nose_template

    t = nose_template()
    th, tw = t.shape
    rng = np.random.default_rng(dr * 31 + dc)
    rows, cols = 40, 40
    depth = rng.normal(0.0, 0.01, (rows, cols))
    r0, c0 = rows - th + dr, cols - tw + dc  # the window's top-left corner in the image
    inside = np.zeros_like(t, dtype=bool)
    inside[: th - dr, : tw - dc] = True
    noisy = t + rng.normal(0.0, 2e-4, t.shape)
    depth[r0 : r0 + th - dr, c0 : c0 + tw - dc] = noisy[inside].reshape(th - dr, tw - dc)
    tip_row0 = 17
    q = 2 * (c0 + tw // 2)  # an axis on a column (even half-column)
    got = _ncc_at(depth, q, t, tip_row0, r0 + tip_row0)
    if not valid:
        assert got == -1.0
        return
    want = np.corrcoef(noisy[inside], t[inside])[0, 1]
    assert got == pytest.approx(want, abs=1e-9) and got > 0.99


def test_an_axis_between_two_columns_takes_the_cells_either_placement_has():
    """An axis between columns (odd half-column q) averages the window at the two placements;
    where one placement has no reading the other's is taken, so that a sparse image (empty cells
    on alternate columns, as a 640 x 480 camera leaves them) keeps its evidence."""
    from knitcap.head.face import _ncc_at
    from knitcap.head.symmetry import nose_template

    t = nose_template()
    th, tw = t.shape
    rows, cols, r0, c0 = 40, 40, 5, 6
    depth = np.full((rows, cols), np.nan)
    depth[r0 : r0 + th, c0 : c0 + tw + 1] = np.hstack([t, t[:, -1:]])  # a smooth nose, one column wider
    depth[:, ::2] = np.nan  # every other column empty: each placement alone has half the cells
    q = 2 * (c0 + tw // 2) + 1
    got = _ncc_at(depth, q, t, 17, r0 + 17)
    assert got > 0.9  # the two placements together fill the window
    assert _ncc_at(depth, q - 1, t, 17, r0 + 17) == -1.0  # one placement alone: about half < 60 %


def test_find_face_takes_the_nose_tip_of_the_foremost_hypothesis_on_its_axis(mannequin, monkeypatch):
    """find_face keeps the chosen candidate (its axis, confidence and method) but takes the nose tip
    of a hypothesis on the same axis whose profile stands more than TIP_FORWARD_MARGIN further
    forward; one on another axis, or within the margin, leaves the tip alone. (On the chosen axis:
    the plane turned by mirroring reads the tip again at the hypothesis's row, which the planted
    twin below does not move.)"""
    from knitcap.head.face import TIP_FORWARD_MARGIN

    pts, vp, _ = _head_points(mannequin, 0.0, 3)
    cands = face_candidates(pts, vp)
    base = find_face(pts, vp, mirror=False)
    k = base.chosen
    chosen = cands[k]
    planted = np.asarray(chosen.nose_tip) + np.array([0.0, 0.0, -0.012])  # a tip 12 mm lower

    def twin(forward_gain: float, same_axis: bool = True):
        axis = chosen.axis if same_axis else dataclasses.replace(chosen.axis, q=chosen.axis.q + 7)
        # a second hypothesis ranked far below the chosen one (its relief and template gone)
        cues = dict(chosen.cues, relief=-0.5, ncc=0.0)
        return dataclasses.replace(
            chosen, axis=axis, cues=cues, nose_tip=planted, forward=chosen.forward + forward_gain
        )

    for gain, same, moved in [
        (2 * TIP_FORWARD_MARGIN, True, True),
        (0.5 * TIP_FORWARD_MARGIN, True, False),
        (2 * TIP_FORWARD_MARGIN, False, False),
    ]:
        extra = twin(gain, same)
        monkeypatch.setattr(face_mod, "face_candidates", lambda *a, _e=extra, **kw: [*cands, _e])
        face = find_face(pts, vp, mirror=False)
        assert face.chosen == k and face.confidence == pytest.approx(base.confidence)
        assert face.method == base.method
        if moved:
            np.testing.assert_allclose(face.symmetry.nose_tip, planted)
        else:
            np.testing.assert_allclose(face.symmetry.nose_tip, base.symmetry.nose_tip)


def test_the_ridge_is_read_past_the_shadow_beside_the_nose(mannequin):
    """The cells 21 mm either side of the nose tip emptied (the shadow a structured-light camera
    leaves beside a nose) over the tip's rows: the ridge cue takes the first reading further out,
    stays within 3 mm of the ridge read on the full image and positive (a nose), where reading the
    empty cells alone gave "no nose" (-0.05) and the ridge gate removed the face."""
    from knitcap.head.face import axis_cues
    from knitcap.head.symmetry import nose_template, template_tip_row

    pts, vp, f = _head_points(mannequin, 0.0, 3)
    truth = _true_direction(f)
    cand = max(face_candidates(pts, vp), key=lambda c: c.axis.d @ truth)
    ax = cand.axis
    img = ax.image
    c, w = ax.q // 2, round(0.021 / img.cell)
    rows = slice(max(cand.tip_row - 3, 0), cand.tip_row + 4)
    depth = img.depth.copy()
    depth[rows, c - w - 1 : c - w + 2] = np.nan  # three columns each side: a shadow 9 mm wide
    depth[rows, c + w - 1 : c + w + 2] = np.nan
    shadowed = dataclasses.replace(ax, image=dataclasses.replace(img, depth=depth))
    cell = img.cell
    got = axis_cues(pts, shadowed, vp, nose_template(cell), template_tip_row(cell), tip_row=cand.tip_row)
    assert got.cues["ridge"] > MIN_RIDGE
    assert abs(got.cues["ridge"] - cand.cues["ridge"]) < 0.003


def test_a_candidate_without_a_template_window_has_no_evidence_either_way(mannequin, monkeypatch):
    """Where no template window fits, ``ncc`` and ``relief`` are the tuning population's means
    (NO_WINDOW_*), not 0: 0 is a window that matched nothing."""
    scene = render_scene(mannequin, yaw_deg=5.0, seed=3)
    f = scene.frame
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint)
    head = pc.points[segment_head(pc.points, pc.viewpoint).head_index]
    monkeypatch.setattr(face_mod, "_ncc_at", lambda *a, **k: -1.0)
    for c in face_candidates(head, pc.viewpoint):
        assert c.cues["ncc"] == face_mod.NO_WINDOW_NCC and c.cues["relief"] == face_mod.NO_WINDOW_RELIEF


# Two candidates of turned-away Kinect v2 heads (the reported population's rm07, placement 10; the
# fresh population's rm13, placement 11): an ear whose window matched the template at 0.03-0.08,
# with a high ridge. With "no window" coded as an NCC of 0 the model had scored them 0.99.
AWAY_EARS = [
    dict(measure=0.173, prominence=-0.001, ridge=0.041, nasion=0.006, chin=0.0, eyes=-0.001,
         tip_depth=0.111, ncc=0.034, relief=-0.011, angle=0.444),
    dict(measure=0.141, prominence=-0.002, ridge=0.039, nasion=0.004, chin=0.0, eyes=-0.003,
         tip_depth=0.111, ncc=0.079, relief=-0.004, angle=0.49),
]  # fmt: skip


def test_a_window_that_matches_nothing_is_evidence_against_a_face():
    m = default_face_model()
    for ear in AWAY_EARS:
        x = np.array([[ear[c] for c in CUES]])
        unknown = np.array(
            [[{**ear, "ncc": face_mod.NO_WINDOW_NCC, "relief": face_mod.NO_WINDOW_RELIEF}[c] for c in CUES]]
        )
        assert m.confidence(m.logit(x))[0] < m.min_confidence
        assert m.logit(x)[0] < m.logit(unknown)[0]


def test_the_model_scores_cues_clipped_to_the_range_it_was_fitted_on():
    """fit_face_model clips each cue to its CLIP_QUANTILE quantiles (np.quantile, computed here
    again); the model clips what it scores the same way, so that a cue far beyond the data scores
    as the data's edge does; the bounds survive the JSON round trip; without them nothing is
    clipped."""
    from knitcap.head.face import FaceModel
    from knitcap.studies.head_fit.calibrate import CLIP_QUANTILE, fit_face_model

    rng = np.random.default_rng(4)
    rows = []
    for k in range(400):
        right = bool(k % 3 == 0)
        cues = {c: float(rng.normal(0.5 if right else 0.0, 1.0)) for c in CUES}
        rows.append({"subject": f"h{k // 8}", "sensor": "kinect1", "placement": k % 8, "away": False,
                     "yaw_deg": 0.0, "right": right, "paper_ncc": 0.0, **cues})  # fmt: skip
    m = fit_face_model(rows, saturation_quantile=None)
    x = np.array([[r[c] for c in CUES] for r in rows])
    np.testing.assert_allclose(m.clip_low, np.quantile(x, CLIP_QUANTILE, axis=0))
    np.testing.assert_allclose(m.clip_high, np.quantile(x, 1 - CLIP_QUANTILE, axis=0))
    far = x[:5] + 1e3 * np.sign(rng.normal(size=(5, len(CUES))))
    np.testing.assert_allclose(m.logit(far), m.logit(np.clip(far, m.clip_low, m.clip_high)))
    back = FaceModel.from_dict(m.to_dict())
    np.testing.assert_array_equal(back.logit(far), m.logit(far))
    bare = dataclasses.replace(m, clip_low=None, clip_high=None)
    assert not np.allclose(bare.logit(far), m.logit(far))
    assert m.meta["clip_quantile"] == CLIP_QUANTILE


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    size=st.sampled_from([3, 5, 7]),
    empty=st.floats(0.0, 0.9),
)
def test_the_range_image_smoothing_is_the_nan_aware_window_mean(seed, size, empty):
    """_smoothed against a brute-force loop over every cell's window: the mean of the window's cells
    that have a reading, empty where fewer than 15 % of the window's cells (counting those beyond the
    image's edge as empty) have one."""
    from knitcap.head.face import SMOOTH_CELLS, _smoothed

    rng = np.random.default_rng(seed)
    img = rng.normal(0.9, 0.01, (9, 11))
    img[rng.uniform(size=img.shape) < empty] = np.nan
    got = _smoothed(img, size)
    h = size // 2
    want = np.full(img.shape, np.nan)
    for r in range(img.shape[0]):
        for c in range(img.shape[1]):
            win = img[max(r - h, 0) : r + h + 1, max(c - h, 0) : c + h + 1]
            ok = np.isfinite(win)
            if ok.sum() > 0.15 * size * size:
                want[r, c] = win[ok].mean()
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=0, atol=1e-12)
    assert SMOOTH_CELLS == 5 and np.array_equal(_smoothed(img), _smoothed(img, 5), equal_nan=True)


def test_a_monotone_cue_saturates_on_its_favourable_side():
    """With ``saturation_quantile`` q, each cue of MONOTONE_CUES is clipped on its favourable side
    at the right candidates' q quantile (the 1 - q quantile of a cue favourable low; np.quantile
    again here), the other cues and sides as CLIP_QUANTILE's; beyond the saturation the score no
    longer changes, whatever the quadratic terms would make of it, and the bounds survive the JSON
    round trip."""
    from knitcap.head.face import FaceModel
    from knitcap.studies.head_fit.calibrate import CLIP_QUANTILE, MONOTONE_CUES, fit_face_model

    rng = np.random.default_rng(7)
    rows = []
    for k in range(400):
        right = bool(k % 3 == 0)
        cues = {c: float(rng.normal(0.8 * MONOTONE_CUES.get(c, 0) if right else 0.0, 1.0)) for c in CUES}
        rows.append({"subject": f"h{k // 8}", "sensor": "kinect1", "placement": k % 8, "away": False,
                     "yaw_deg": 0.0, "right": right, "paper_ncc": 0.0, **cues})  # fmt: skip
    q = 0.75
    m = fit_face_model(rows, saturation_quantile=q)
    x = np.array([[r[c] for c in CUES] for r in rows])
    right = np.array([r["right"] for r in rows])
    lo, hi = np.quantile(x, CLIP_QUANTILE, axis=0), np.quantile(x, 1 - CLIP_QUANTILE, axis=0)
    for k, c in enumerate(CUES):
        sign = MONOTONE_CUES.get(c, 0)
        want_lo = np.quantile(x[right, k], 1 - q) if sign < 0 else lo[k]
        want_hi = np.quantile(x[right, k], q) if sign > 0 else hi[k]
        assert m.clip_low[k] == pytest.approx(want_lo) and m.clip_high[k] == pytest.approx(want_hi), c
        if sign:
            base = np.tile(np.median(x, axis=0), (4, 1))
            edge = m.clip_high[k] if sign > 0 else m.clip_low[k]
            base[:, k] = edge + sign * np.array([0.0, 0.1, 1.0, 1e3])
            np.testing.assert_allclose(m.logit(base), m.logit(base[:1]).repeat(4))
    back = FaceModel.from_dict(m.to_dict())
    np.testing.assert_array_equal(back.clip_high, m.clip_high)
    assert m.meta["saturation_quantile"] == q
    with pytest.raises(ValueError, match="saturation quantile"):
        fit_face_model(rows, saturation_quantile=1.0)


def _synthetic_candidates(seed: int, heads: int = 60) -> list[dict]:
    """Candidate rows of ``heads`` heads, 2 frames of 4 candidates each, every fifth frame turned
    away; the right candidate's cues drawn 0.6 SD higher than the others'."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(8 * heads):
        frame = k // 4
        away = frame % 5 == 4
        right = k % 4 == 0 and not away
        cues = {c: float(rng.normal(0.6 if right else 0.0, 1.0)) for c in CUES}
        rows.append({"subject": f"h{k // 8:02d}", "sensor": "kinect1", "placement": frame % 2, "away": away,
                     "yaw_deg": 0.0, "right": right, "paper_ncc": 0.0, **cues})  # fmt: skip
    return rows


def test_a_seeded_cross_validation_deals_the_heads_of_a_seeded_permutation():
    """``cross_validate(seed=s)`` is the sum, over folds, of a model fitted on the other folds'
    heads deciding the fold's frames, the heads dealt in the order of
    ``default_rng(s).permutation`` of their sorted names, recomputed here by hand; without a seed,
    in their sorted order; another seed gives another split."""
    from knitcap.studies.head_fit.calibrate import cross_validate, decide_frames, fit_face_model

    rows = _synthetic_candidates(3)

    def by_hand(order: list[str], folds: int) -> dict[str, int]:
        total: dict[str, int] = {}
        for f in range(folds):
            test = set(order[f::folds])
            model = fit_face_model([r for r in rows if r["subject"] not in test])
            for key, v in decide_frames(model, [r for r in rows if r["subject"] in test]).items():
                total[key] = total.get(key, 0) + v
        return total

    names = sorted({r["subject"] for r in rows})
    assert cross_validate(rows, folds=3) == by_hand(names, 3)
    assert cross_validate(rows, folds=3, seed=0) != cross_validate(rows, folds=3)  # the split matters here
    for seed in (0, 5):
        order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
        assert order != names
        assert cross_validate(rows, folds=3, seed=seed) == by_hand(order, 3)


def test_the_calibration_records_the_sorted_split_and_the_random_ones(tmp_path):
    """``write_calibration`` stores in the model's meta the cross-validation by sorted name and, per
    seed of CV_SPLIT_SEEDS, the seeded splits' counts (recomputed here with ``cross_validate``);
    the model it writes is the one ``fit_face_model`` fits on all rows, its candidates are written
    beside it, and without ``install`` the packaged model is left as it was."""
    import json

    from knitcap.head.face import MODEL_PATH, FaceModel
    from knitcap.studies.head_fit.calibrate import cross_validate, fit_face_model
    from knitcap.studies.head_fit.study import CV_SPLIT_SEEDS, write_calibration

    rows = _synthetic_candidates(11, heads=30)
    packaged = MODEL_PATH.read_bytes()
    run_settings = {"population": "tuning", "seed": 0, "sensors": ["kinect1"]}
    subjects = sorted({r["subject"] for r in rows})
    result = {"rows": rows, "subjects": subjects, "command": "test", "wall_s": 1.0, "settings": run_settings}
    path = write_calibration(result, tmp_path)
    data = json.loads(path.read_text())
    meta = data["meta"]
    assert meta["cross_validated"] == {"folds": 2, "by": "head", **cross_validate(rows, folds=2)}
    splits = meta["cross_validated_splits"]
    assert splits["seeds"] == list(CV_SPLIT_SEEDS) and len(CV_SPLIT_SEEDS) >= 2
    for i, seed in enumerate(CV_SPLIT_SEEDS):
        want = cross_validate(rows, folds=2, seed=seed)
        assert {key: splits[key][i] for key in want} == want
    assert len(set(zip(splits["faces_refused"], splits["faces_wrong"], strict=True))) > 1  # they differ here
    got, want = FaceModel.from_dict(data), fit_face_model(rows)
    np.testing.assert_array_equal(got.weights, want.weights)
    assert got.min_confidence == want.min_confidence
    assert (tmp_path / "face-candidates.csv").read_text().startswith("subject,")
    assert MODEL_PATH.read_bytes() == packaged


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), q=st.floats(0.05, 0.95), width=st.floats(0.0, 3.0))
def test_the_saturation_bounds_stay_within_the_given_ones_and_never_cross(seed, q, width):
    """Each monotone cue's favourable bound is the right candidates' quantile (np.quantile, the q
    one for a cue favourable high, 1 - q low) clamped into the given [lo, hi]; the other bound and
    the other cues are the given ones; lo <= hi always; the inputs are not changed."""
    from knitcap.studies.head_fit.calibrate import MONOTONE_CUES, saturation_bounds

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(50, len(CUES)))
    right = rng.random(50) < 0.3
    right[0] = True
    lo = rng.normal(size=len(CUES)) - width
    hi = lo + rng.uniform(0.0, 2.0 * width, size=len(CUES))
    lo0, hi0 = lo.copy(), hi.copy()
    got_lo, got_hi = saturation_bounds(x, right, lo, hi, q)
    np.testing.assert_array_equal(lo, lo0)
    np.testing.assert_array_equal(hi, hi0)
    assert np.all(got_lo <= got_hi) and np.all(got_lo >= lo) and np.all(got_hi <= hi)
    for k, c in enumerate(CUES):
        sign = MONOTONE_CUES.get(c, 0)
        want_lo, want_hi = lo[k], hi[k]
        if sign > 0:
            want_hi = min(max(np.quantile(x[right, k], q), lo[k]), hi[k])
        elif sign < 0:
            want_lo = min(max(np.quantile(x[right, k], 1 - q), lo[k]), hi[k])
        assert (got_lo[k], got_hi[k]) == pytest.approx((want_lo, want_hi), abs=1e-12), c


def test_saturation_without_the_clip_leaves_the_other_bounds_at_the_data_range(tmp_path):
    """With ``clip_quantile=None``, the bounds a saturation does not set are the data's minimum and
    maximum: the model scores every candidate it was fitted on as it saw it, and it is finite, so
    it is written as JSON and read back."""
    import json

    from knitcap.fileio import write_json_atomic
    from knitcap.head.face import FaceModel
    from knitcap.studies.head_fit.calibrate import MONOTONE_CUES, fit_face_model

    rows = _synthetic_candidates(5, heads=20)
    m = fit_face_model(rows, clip_quantile=None, saturation_quantile=0.8)
    x = np.array([[r[c] for c in CUES] for r in rows])
    for k, c in enumerate(CUES):
        sign = MONOTONE_CUES.get(c, 0)
        if sign <= 0:
            assert m.clip_high[k] == x[:, k].max(), c
        if sign >= 0:
            assert m.clip_low[k] == x[:, k].min(), c
    write_json_atomic(m.to_dict(), tmp_path / "m.json")
    back = FaceModel.from_dict(json.loads((tmp_path / "m.json").read_text()))
    np.testing.assert_array_equal(back.clip_low, m.clip_low)
    np.testing.assert_allclose(back.logit(x), m.logit(x))


@pytest.mark.parametrize(
    "content, args, message",
    [
        ("subject,placement\nh00,0\n", [], "its columns lack"),
        ("", [], "not a face-candidates.csv"),
        ("subject,sensor,placement\nh00,kinect1\n", [], "not a face-candidates.csv"),
        (None, ["--saturation", "0.5", "--l2", ""], "saturation needs right candidates"),
        (None, ["--repeats", "-1"], "--repeats must be 0 or more"),
        (None, ["--l2", "0"], "penalties be positive"),
    ],
)
def test_the_variants_script_refuses_bad_input_with_one_line(tmp_path, content, args, message):
    """``scripts/face_model_cv.py`` run as users run it, in a subprocess: bad files and arguments
    end with one line naming the problem and a non-zero exit, never a traceback."""
    import csv

    path = tmp_path / "face-candidates.csv"
    if content is None:  # a well-formed file with no right candidate at all
        rows = [{**r, "right": False} for r in _synthetic_candidates(2, heads=4)]
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    else:
        path.write_text(content)
    proc = _run_script("face_model_cv.py", str(path), *args)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr, proc.stderr


def _run_script(name: str, *args: str):
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / name
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, env=env)


def test_the_frame_script_prints_the_candidates_find_face_decides_on():
    """``scripts/face_candidates_of_frame.py`` on a procedural head of the report population: one
    line per candidate of ``face_candidate_rows`` (recomputed here, with its label and its
    confidence under the packaged model) and the frame's decision."""
    from knitcap.head.face import default_face_model
    from knitcap.studies.head_fit.population import placements
    from knitcap.studies.head_fit.study import PopulationSettings, specs_of
    from knitcap.studies.head_fit.subjects import build_subject
    from knitcap.studies.head_fit.trials import face_candidate_rows

    proc = _run_script("face_candidates_of_frame.py", "rm00", "kinect1", "0")
    assert proc.returncode == 0, proc.stderr
    s = PopulationSettings()
    spec = specs_of(s)[0]
    rows = face_candidate_rows(
        build_subject(spec, None, seed=0), placements(0, 10, 2, 0, "report")[0], "kinect1"
    )
    m = default_face_model()
    conf = m.confidence(m.logit(np.array([[r[c] for c in CUES] for r in rows], float)))
    lines = [ln.split() for ln in proc.stdout.splitlines() if ln[:3].strip().isdigit()]
    assert len(lines) == len(rows) > 0
    for k, (ln, r) in enumerate(zip(lines, rows, strict=True)):
        assert int(ln[0]) == k and ln[1] == ("yes" if r["right"] else "no")
        assert float(ln[-1]) == pytest.approx(conf[k], abs=6e-4)
    assert proc.stdout.splitlines()[-1].startswith("decided: {'faces_refused': ")


@pytest.mark.parametrize(
    "args, message",
    [
        (["zz99", "d435", "4"], "no head 'zz99'"),
        (["rm00", "d435", "99"], "placement must lie in"),
        (["rm00", "foo", "4"], "sensor must be one of"),
        (["rm00", "d435", "0", "--model", "/nonexistent/face_model.json"], "not a face model"),
    ],
)
def test_the_frame_script_refuses_bad_input_with_one_line(args, message):
    proc = _run_script("face_candidates_of_frame.py", *args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and message in lines[0], proc.stderr
