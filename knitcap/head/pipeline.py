"""One depth cloud to the head ellipsoid: the whole of paper §III.

    cloud -> (a) segment_head -> (b) find_face (symmetry minima judged by evidence, the paper's
          template match where it is confident) -> (c) fit_tilt -> (d) initial_ellipsoid
          -> (e) refine_ellipsoid (Active-CMA-ES on the upper-head points, the outline's rays
          meeting the head at the rim's measured incidence, b and c apart)
          -> (f) head_spheroid (the paper's b = c spheroid nearest that surface above the nose) -> HeadModel

The work happens in the fitting frame (+z up, see :mod:`knitcap.head.cloud_io`); the returned head
is in the cloud's own frame. Its ``extra`` holds what ``knitcap.head/1`` files carry besides the
ellipsoid: ``rmsd_upper_head`` (m, over all upper-head points), ``rmsd_history`` (m, per
generation, on the objective's points), the initial ellipsoid, ``face`` (how the face was found
and the confidence, :mod:`knitcap.head.face`), ``triaxial`` (the refinement's triaxial head, before
(f)), ``camera2base`` (the extrinsics, when the cloud was mapped into a robot's base frame) and the
fit's bookkeeping.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.cloud_io import PointCloud, cloud_from_points
from knitcap.head.face import find_face
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS, MAX_POINTS, STEP_TOL
from knitcap.head.footprint import (
    FLYING_JUMP,
    MAX_INCIDENCE_DEG,
    VEIL_DEG,
    flying_pixel_mask,
    footprint_weights,
    veil_mask,
)
from knitcap.head.heuristics import initial_ellipsoid
from knitcap.head.model import HeadModel
from knitcap.head.no_return import no_return_rays
from knitcap.head.nose_hole import MAX_HIDDEN_AHEAD, NoseHole, nose_hole
from knitcap.head.outline import OUTLINE_CAP, OUTLINE_WEIGHT, outline_rays
from knitcap.head.prior import ProportionPrior
from knitcap.head.refine import refine_ellipsoid
from knitcap.head.rim import rim_incidence_deg as rim_incidence
from knitcap.head.rim import rim_sine, usable_rim_deg
from knitcap.head.segment import segment_head
from knitcap.head.silhouette import RAY_WEIGHT, free_space_rays
from knitcap.head.tilt import fit_tilt, tilt_frame
from knitcap.head.upper_spheroid import head_spheroid


def upper_head_mask(points: ArrayLike, ellipsoid: Ellipsoid) -> np.ndarray:
    """Points above the ellipsoid's uv-plane (paper §III-B: "the upper head points")."""
    return (np.asarray(points, float) - ellipsoid.center) @ ellipsoid.w > 0


def _subsample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= k else np.sort(rng.choice(n, size=k, replace=False))


def face_search_points(
    pc: PointCloud, head_index: ArrayLike, viewpoint: ArrayLike | None, veil_deg: float | None = VEIL_DEG
) -> tuple[np.ndarray, int]:
    """The head's points (``head_index`` into ``pc.points``) the face search runs on, and how many
    were left out: without the far ends of veils (:func:`knitcap.head.footprint.veil_mask`, at
    ``veil_deg``) where the cloud is organised and ``viewpoint`` (the camera, fitting frame) is
    known, unless that would leave fewer than half of them; all of them otherwise (``veil_deg``
    None included)."""
    idx = np.asarray(head_index, np.int64)
    head = pc.points[idx]
    if veil_deg is None or viewpoint is None or pc.pixels is None or pc.image_shape is None:
        return head, 0
    veil = veil_mask(pc.points, pc.pixels, pc.image_shape, viewpoint, max_angle_deg=veil_deg, subset=idx)
    n = int(np.count_nonzero(veil))
    if 2 * n > len(idx):
        return head, 0
    return head[~veil], n


def fit_head(
    cloud: PointCloud | ArrayLike,
    *,
    viewpoint: ArrayLike | None = None,
    roi: tuple[float, float, float, float, float, float] | None = None,
    generations: int = GENERATIONS,
    max_generations: int | None = MAX_GENERATIONS,
    step_tol: float = STEP_TOL,
    popsize: int = 8,
    max_points: int = MAX_POINTS,
    seed: int = 1,
    frame_id: str | None = None,
    face_toward: ArrayLike | None = None,
    prior: ProportionPrior | None = None,
    silhouette: bool = True,
    no_return: bool = False,
    outline: bool = True,
    outline_weight: float = OUTLINE_WEIGHT,
    outline_cap: float | None = OUTLINE_CAP,
    on_generation: Callable[[int, float], None] | None = None,
    footprint: bool = True,
    max_incidence_deg: float = MAX_INCIDENCE_DEG,
    flying_jump: float | None = FLYING_JUMP,
    veil_deg: float | None = VEIL_DEG,
    mirror: bool = True,
    refuse_hidden_nose: bool = False,
    max_hidden_ahead: float = MAX_HIDDEN_AHEAD,
    triaxial: bool = True,
    rim_incidence_deg: float | None = None,
) -> HeadModel:
    """Fit the head ellipsoid to one depth cloud (paper §III). ``cloud`` is a :class:`PointCloud`
    or an (n x 3 / H x W x 3) array in metres with +z up; ``viewpoint`` overrides the cloud's
    (fitting frame); without any viewpoint the symmetry search covers all directions. CMA-ES uses a
    random subsample of at most ``max_points`` upper-head points (seeded); the reported RMSD uses
    all of them. CMA-ES runs ``generations`` generations, then on until converged (``step_tol``) or
    ``max_generations`` (None: exactly ``generations``; :func:`knitcap.head.refine.refine_ellipsoid`).
    ``roi`` is a box in the fitting frame. ``face_toward`` is a known face direction (the cloud's
    frame). ``frame_id`` names the head's frame (default: the cloud's, else world).
    ``prior``: also optimise b = c under a prior on the head's proportions (:mod:`knitcap.head.prior`);
    ``silhouette``: also keep the ellipsoid's upper half out of the rays the camera saw past the
    head (:mod:`knitcap.head.silhouette`); ``no_return``: with the silhouette, also keep it out of
    the rays of the pixels without a reading beside the head, and weigh every ray like
    :data:`knitcap.head.silhouette.RAY_WEIGHT` points (:mod:`knitcap.head.no_return`; off by
    default: measured mixed on the tuning population, docs/results/head-fit-population.md);
    ``outline``: also make the ellipsoid touch the rays that graze the head's outline in the image,
    weighted by ``outline_weight``, each ray's gap clipped to +-``outline_cap`` m
    (:mod:`knitcap.head.outline`; on by default: it sizes the unseen back of the head).
    ``footprint``: weigh each objective point by the surface its pixel covers (incidence bounded
    by ``max_incidence_deg``) and leave out the flying pixels of an organised cloud (a range more
    than ``flying_jump`` m from both ends of its 3 x 3 window's; None: kept)
    (:mod:`knitcap.head.footprint`; on by default, needs the camera's position).
    ``veil_deg``: the face search leaves out the far ends of veils, the neighbours of a depth jump
    within that angle of the viewing ray (:func:`face_search_points`; None: every head point).
    ``mirror``: refine the face's symmetry plane by mirroring its points once the face is chosen
    (:mod:`knitcap.head.mirror`; on by default).
    The face found is checked for a nose hidden in a hole of the data (:mod:`knitcap.head.nose_hole`;
    an organised cloud with the camera's position known): the camera saw nothing ``max_hidden_ahead``
    (m) or more ahead of the nose tip found, where a nose could stand. The check is recorded in
    ``extra["face"]["nose_hole"]``; ``refuse_hidden_nose`` also refuses such a face (off by default:
    on the report populations it refused more right fits than wrong ones; never with
    ``face_toward``, the user's word standing).
    ``triaxial`` (with the outline): refine the head's length b and height c apart, then take the
    paper's spheroid (b = c) as the one nearest that triaxial surface above the nose tip + 3 cm
    (:mod:`knitcap.head.upper_spheroid`; on by default: the head's length and height differ, and a
    spheroid refined directly sized the unseen back by whichever the camera saw). The triaxial
    ellipsoid is kept in ``extra["triaxial"]``.
    ``rim_incidence_deg``: the incidence (degrees) at which the outline's rays meet the head, the
    sensor's largest incidence (:mod:`knitcap.head.rim`); None (the default): measured on the
    frame's upper-head points; 90: the rays graze the head.
    The silhouette and the outline need the camera's position: without a known
    viewpoint neither is used."""
    t_start = time.perf_counter()
    if not (math.isfinite(max_incidence_deg) and 0.0 < max_incidence_deg < 90.0):
        raise KnitcapError(f"the largest incidence must be in (0, 90) degrees, got {max_incidence_deg}")
    if flying_jump is not None and not (math.isfinite(flying_jump) and flying_jump > 0):
        raise KnitcapError(f"the flying-pixel jump must be finite and > 0 (m), got {flying_jump}")
    if veil_deg is not None and not (math.isfinite(veil_deg) and 0.0 < veil_deg < 90.0):
        raise KnitcapError(f"the veil angle must be in (0, 90) degrees, got {veil_deg}")
    if not (math.isfinite(max_hidden_ahead) and max_hidden_ahead > 0):
        raise KnitcapError(f"the hidden-nose distance must be finite and > 0 (m), got {max_hidden_ahead}")
    if rim_incidence_deg is not None and not (
        math.isfinite(rim_incidence_deg) and 45.0 <= rim_incidence_deg <= 90.0
    ):
        raise KnitcapError(f"the rim's incidence must be in [45, 90] degrees, got {rim_incidence_deg}")
    pc = cloud if isinstance(cloud, PointCloud) else cloud_from_points(cloud)
    vp = pc.viewpoint if viewpoint is None else np.asarray(viewpoint, float)
    pts = pc.points
    timings: dict[str, float] = {}

    t = time.perf_counter()
    seg = segment_head(pts, vp, roi=roi)
    head = pts[seg.head_index]
    timings["segment"] = time.perf_counter() - t

    t = time.perf_counter()
    toward = None if face_toward is None else pc.cloud2fit @ np.asarray(face_toward, float).reshape(3)
    # no camera position known: search every direction, and do not judge how the face is turned
    known = viewpoint is not None or pc.viewpoint_known
    face_pts, n_veil = face_search_points(pc, seg.head_index, vp if known else None, veil_deg)
    face = find_face(face_pts, vp if known else None, face_toward=toward, mirror=mirror)
    sym = face.symmetry
    timings["symmetry"] = time.perf_counter() - t

    t = time.perf_counter()
    hole = NoseHole(checked=False)
    if known:
        hole = nose_hole(
            pts, pc.pixels, pc.image_shape, seg.head_index, vp, sym.nose_tip, sym.normal, sym.v,
            rng=np.random.default_rng([seed, 4]), max_hidden_ahead=max_hidden_ahead,
        )  # fmt: skip
    timings["nose_hole"] = time.perf_counter() - t
    if hole.nose_may_be_hidden and refuse_hidden_nose and face_toward is None:
        raise KnitcapError(
            f"{hole.message()}; fuse several frames (fit-head F1 F2 ...), capture again, or give "
            "--face-toward X,Y,Z to fit it anyway"
        )

    t = time.perf_counter()
    tilt = fit_tilt(head, sym.nose_tip, sym.normal)
    rot0 = tilt_frame(sym.normal, tilt.alpha)
    timings["tilt"] = time.perf_counter() - t

    t = time.perf_counter()
    init = initial_ellipsoid(head, sym.nose_tip, rot0)
    upper_mask = upper_head_mask(head, init.ellipsoid)
    upper = head[upper_mask]
    if len(upper) < 50:
        raise KnitcapError(f"too few upper-head points ({len(upper)}) above the initial ellipsoid's centre")
    rng = np.random.default_rng(seed)
    # the objective's points: with the camera's position and the footprint weights, neither the
    # flying pixels nor the points' own sampling density decide the fit (knitcap.head.footprint)
    weigh = footprint and known
    pool = upper
    if weigh and flying_jump is not None and pc.pixels is not None and pc.image_shape is not None:
        head_upper = seg.head_index[upper_mask]
        flying = flying_pixel_mask(pts, pc.pixels, pc.image_shape, vp, jump=flying_jump, subset=head_upper)
        if np.count_nonzero(~flying) >= 50:
            pool = pts[head_upper[~flying]]
    sub = pool[_subsample(len(pool), max_points, rng)]
    sub_w = footprint_weights(sub, head, vp, init.ellipsoid, max_incidence_deg) if weigh else None
    timings["initialise"] = time.perf_counter() - t

    t = time.perf_counter()
    free = None
    nr = np.zeros((0, 3))
    # the free space and the outline are rays from the camera: without its position there are none
    # (the paper's b = c = 3/4 d_vert then sizes the back)
    if silhouette and known:
        if no_return:
            nr = no_return_rays(
                pts, pc.pixels, pc.image_shape, seg.head_index, vp, rng=np.random.default_rng([seed, 2])
            )
        free = free_space_rays(pts, seg.head_index, vp, rng=np.random.default_rng([seed, 1]), no_return=nr)
    rim = None
    rim_deg: float | None = None
    rim_measured_deg: float | None = None
    if outline and known:
        rim_rng = np.random.default_rng([seed, 3])
        rim = outline_rays(pts, seg.head_index, vp, pixels=pc.pixels, shape=pc.image_shape, rng=rim_rng)
        rim_deg = rim_incidence_deg
        if rim_deg is None:
            rim_measured_deg = rim_incidence(upper, vp, rng=np.random.default_rng([seed, 5]))
            rim_deg = usable_rim_deg(rim_measured_deg)
        rim = replace(rim, sin_rim=rim_sine(rim_deg))
    use_triaxial = triaxial and rim is not None and len(rim) > 0 and outline_weight > 0
    ref = refine_ellipsoid(
        init.ellipsoid, sym.nose_tip, sub, generations=generations, max_generations=max_generations,
        step_tol=step_tol, popsize=popsize, seed=seed,
        on_generation=on_generation, prior=prior, free_space=free,
        free_weight=RAY_WEIGHT if no_return else 1.0, outline=rim, outline_weight=outline_weight,
        outline_cap=outline_cap, weights=sub_w, triaxial=use_triaxial,
    )  # fmt: skip
    ell_fit = ref.ellipsoid
    tri = None
    spheroid_cut = None
    if use_triaxial:
        tri = ell_fit
        ell_fit, spheroid_cut = head_spheroid(tri, sym.nose_tip)
    rmsd = float(np.sqrt(np.mean(ell_fit.signed_distance(upper) ** 2)))
    timings["refine"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start

    # Back to the cloud's own frame: fitting = cloud2fit @ cloud.
    back = pc.cloud2fit.T
    ell = Ellipsoid.from_rotation(back @ ell_fit.center, back @ ell_fit.head2world, ell_fit.semi_axes)
    init_back = Ellipsoid.from_rotation(
        back @ init.ellipsoid.center, back @ init.ellipsoid.head2world, init.ellipsoid.semi_axes
    )
    plane_normal = ell_fit.u
    extra: dict[str, Any] = {
        "units": "m",
        "face": {**face.to_dict(), "nose_hole": hole.to_dict()},
        "rmsd_upper_head": rmsd,
        "rmsd_history": [float(x) for x in ref.rmsd_history],
        "initial": init_back.to_dict(),
        "fit": {
            "source": pc.source,
            "n_points_cloud": len(pts),
            "n_head_points": len(head),
            "n_upper_head_points": len(upper),
            "n_objective_points": len(sub),
            "n_flying_pixels": len(upper) - len(pool),
            "n_veil_points": n_veil,
            "footprint_weights": sub_w is not None,
            "max_incidence_deg": float(max_incidence_deg) if sub_w is not None else None,
            "generations": int(generations),
            "generations_run": int(ref.generations),
            "max_generations": None if max_generations is None else int(max_generations),
            "step_tol": float(step_tol),
            "converged": ref.converged,
            "popsize": int(popsize),
            "seed": int(seed),
            "evaluations": int(ref.evaluations),
            "symmetry_measure": sym.measure,
            "nose_ncc": sym.ncc,
            "tilt_alpha_deg": math.degrees(tilt.alpha),
            "tilt_points": tilt.n_points,
            "tilt_nose_points_excluded": tilt.n_nose_excluded,
            "gamma_prime_deg": math.degrees(float(ref.params[1])),
            "prior": None if prior is None else prior.to_dict(),
            "silhouette_rays": 0 if free is None else len(free),
            "no_return_rays": 0 if free is None else len(nr),
            "outline_rays": 0 if rim is None else len(rim),
            "outline_weight": float(outline_weight) if rim is not None else 0.0,
            "outline_cap": outline_cap if rim is not None else None,
            "rim_incidence_deg": rim_deg if rim is not None else None,
            "rim_measured": rim_deg is not None and rim_measured_deg is not None,
            "rim_incidence_measured_deg": rim_measured_deg,
            "triaxial": tri is not None,
            "spheroid_cut_m": spheroid_cut,
            "d_vert": init.d_vert,
            "timings_s": timings,
            "viewpoint": (back @ vp).tolist(),
        },
    }
    if tri is not None:
        extra["triaxial"] = Ellipsoid.from_rotation(
            back @ tri.center, back @ tri.head2world, tri.semi_axes
        ).to_dict()
    if pc.camera2base is not None:
        extra["camera2base"] = pc.camera2base.to_dict()
    return HeadModel(
        ellipsoid=ell,
        frame_id=frame_id or pc.frame_id or "world",
        nose_tip=back @ sym.nose_tip,
        symmetry_plane=(back @ sym.nose_tip, back @ plane_normal),
        extra=extra,
    )
