"""Step (e) of paper §III-B: refine (a, gamma', C_v, C_w) with Active-CMA-ES.

"The parameter tuple (a, gamma', C_v, C_w) is optimized using Active-CMA-ES. As objective function,
we use the mean squared distance of the upper head points (those lying above the old uv-plane) from
the ellipsoid." gamma' rotates the initial ellipsoid about the axis w' through the nose tip along w;
C_v and C_w then move the centre along the new v and w (within the new symmetry plane); b = c and
alpha, beta stay at their initial values.

Beyond the paper (issue 14, item 3): with a :class:`ProportionPrior`, b = c becomes a fifth
variable, and the objective adds the prior's penalty on the head's proportion a / b (the unseen
back of the head is then sized by the visible front, top and sides together with what heads are
like, instead of by the height above the nose alone): see :mod:`knitcap.head.prior`. With an
:class:`~knitcap.head.outline.Outline` (the default of :func:`knitcap.head.pipeline.fit_head`), b = c
is free too and the objective adds the weighted mean squared gap between the ellipsoid and the rays
that graze the head's outline (:mod:`knitcap.head.outline`); with a
:class:`~knitcap.head.silhouette.FreeSpace`, the squared depths to which it crosses rays the camera
saw past the head.

Speed: a generation's lambda = 8 candidate ellipsoids are evaluated in one vectorised call of
:func:`knitcap.geometry.distance.batch_ellipsoid_signed_distance` (Newton on Eberly's secular
equation, batched over the candidates).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.distance import NEWTON_ITERATIONS, newton_signed_distance_parts
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS, STEP_TOL
from knitcap.head.outline import OUTLINE_CAP, Outline
from knitcap.head.prior import ProportionPrior
from knitcap.head.silhouette import FreeSpace

FloatArray = NDArray[np.float64]

#: Scales of the CMA-ES variables (a, gamma', C_v, C_w[, b[, c]]): metres, radians, metres, metres,
#: metres, metres.
PARAM_SCALE = np.array([0.01, 0.05, 0.01, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class Refinement:
    """The refined ellipsoid, the best parameters (a, gamma', C_v, C_w), the RMSD (m) of the
    objective points per generation (best so far; index 0 = the initial ellipsoid), the count
    of objective evaluations, the generations run, and whether CMA-ES had converged when it stopped
    (every standard deviation below the step tolerance; None: not asked, a fixed budget)."""

    ellipsoid: Ellipsoid
    params: FloatArray
    rmsd_history: FloatArray
    evaluations: int
    generations: int = 0
    converged: bool | None = None


def candidate_ellipsoids(
    initial: Ellipsoid, nose_tip: ArrayLike, params: ArrayLike
) -> tuple[FloatArray, ...]:
    """Centres (k, 3), rotations (k, 3, 3) and semi-axes (k, 3) for parameter rows (a, gamma', C_v,
    C_w) (k, 4): the initial ellipsoid turned by gamma' about the axis through the nose tip along w,
    moved by C_v and C_w along the new v and w, with the new a (paper §III-B); a fifth column is
    the new b = c, and with a sixth, b (the length) and c (the height) apart (a triaxial head)."""
    x = np.atleast_2d(np.asarray(params, float))
    nose = np.asarray(nose_tip, float)
    w = initial.w
    kx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    g = x[:, 1]
    # Rodrigues' rotation about w by gamma', one per candidate
    rot_g = (
        np.eye(3)[None]
        + np.sin(g)[:, None, None] * kx[None]
        + (1 - np.cos(g))[:, None, None] * (kx @ kx)[None]
    )
    rots = rot_g @ initial.head2world[None]
    centers = nose + np.einsum("kij,j->ki", rot_g, initial.center - nose)
    centers = centers + x[:, 2:3] * rots[:, :, 1] + x[:, 3:4] * rots[:, :, 2]
    if x.shape[1] > 5:
        axes = np.stack([x[:, 0], x[:, 4], x[:, 5]], axis=1)
    elif x.shape[1] > 4:
        axes = np.stack([x[:, 0], x[:, 4], x[:, 4]], axis=1)
    else:
        axes = np.stack([x[:, 0], np.full(len(x), initial.b), np.full(len(x), initial.c)], axis=1)
    return centers, rots, axes


def mean_squared_distance(
    points: ArrayLike,
    centers: FloatArray,
    rots: FloatArray,
    axes: FloatArray,
    weights: FloatArray | None = None,
) -> FloatArray:
    """Mean squared distance of ``points`` (n, 3) from each candidate ellipsoid: (k,); with
    ``weights`` (n,), the weighted mean."""
    p = np.asarray(points, float)
    # the local coordinates l_i = sum_j (p_j - c_j) R_ji one (k, n) array at a time: the operations
    # of einsum("knj,kji->kni") in its order (the same bits), without its strided (k, n, 3) array
    rel = [p[None, :, j] - centers[:, j, None] for j in range(3)]
    local = [
        rel[0] * rots[:, 0, i, None] + rel[1] * rots[:, 1, i, None] + rel[2] * rots[:, 2, i, None]
        for i in range(3)
    ]
    d = newton_signed_distance_parts(local, axes, NEWTON_ITERATIONS)
    if weights is None:
        return np.mean(d * d, axis=1)
    return (d * d) @ weights / np.sum(weights)


def refine_ellipsoid(
    initial: Ellipsoid,
    nose_tip: ArrayLike,
    points: ArrayLike,
    *,
    generations: int = GENERATIONS,
    max_generations: int | None = MAX_GENERATIONS,
    step_tol: float = STEP_TOL,
    popsize: int = 8,
    sigma0: float = 1.0,
    seed: int = 1,
    on_generation: Callable[[int, float], None] | None = None,
    prior: ProportionPrior | None = None,
    free_space: FreeSpace | None = None,
    free_weight: float = 1.0,
    outline: Outline | None = None,
    outline_weight: float = 0.0,
    outline_cap: float | None = OUTLINE_CAP,
    weights: ArrayLike | None = None,
    triaxial: bool = False,
) -> Refinement:
    """Active-CMA-ES (pycma, ``CMA_active``) on (a, gamma', C_v, C_w), minimising the mean squared
    distance of ``points`` (the upper-head points) from the ellipsoid (paper §III-B); with a
    ``prior`` or ``free_space``, also on b = c, plus the prior's penalty and the squared depths to
    which the ellipsoid's upper half crosses the free-space rays (each weighted like
    ``free_weight`` points; :data:`knitcap.head.silhouette.RAY_WEIGHT` with the no-return rays); with
    ``weights`` (one per point, >= 0), the weighted mean of the squared distances; with
    an ``outline``, also on b = c, plus ``outline_weight`` times the mean squared gap between the
    ellipsoid and the outline's rays (:mod:`knitcap.head.outline`), each gap clipped to
    +-``outline_cap`` (m; None: not clipped). ``triaxial`` (with b free): b and c apart, a sixth
    variable, so that the head's length and height are fitted each (:mod:`knitcap.head.upper_spheroid`
    takes the paper's spheroid from the result). The
    variables are scaled by :data:`PARAM_SCALE`; ``sigma0`` is the initial step in those units.

    The budget: ``generations`` generations, then on until CMA-ES has converged, every one of its
    standard deviations (pycma's ``stds``, in the scaled variables) below ``step_tol``, or
    ``max_generations`` have run (:mod:`knitcap.head.fit_defaults` says why). ``max_generations``
    None (or not above ``generations``) is the paper's fixed budget of ``generations``."""
    import cma

    p = np.asarray(points, float)
    if len(p) < 10:
        raise KnitcapError(f"too few upper-head points to fit the ellipsoid ({len(p)})")
    if generations < 0 or popsize < 2:
        raise KnitcapError("generations must be >= 0 and the population >= 2")
    if max_generations is not None and max_generations < 0:
        raise KnitcapError(f"max_generations must be >= 0 or None, got {max_generations}")
    if not (math.isfinite(step_tol) and step_tol > 0):
        raise KnitcapError(f"the step tolerance must be finite and > 0, got {step_tol}")
    longest = generations if max_generations is None else max(generations, max_generations)
    if not (math.isfinite(outline_weight) and outline_weight >= 0):
        raise KnitcapError(f"the outline's weight must be finite and >= 0, got {outline_weight}")
    if outline_cap is not None and not (math.isfinite(outline_cap) and outline_cap > 0):
        raise KnitcapError(f"the outline's cap must be finite and > 0 (m), got {outline_cap}")
    use_outline = outline is not None and len(outline) > 0 and outline_weight > 0
    free_b = prior is not None or free_space is not None or use_outline
    x0 = np.array(
        [initial.a, 0.0, 0.0, 0.0]
        + ([initial.b] if free_b else [])
        + ([initial.c] if free_b and triaxial else [])
    )
    n_pts = len(p)
    w = None if weights is None else np.asarray(weights, float)
    if w is not None and (w.shape != (n_pts,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0):
        raise KnitcapError(f"the points' weights must be {n_pts} finite numbers >= 0, not all 0")
    scale = PARAM_SCALE[: len(x0)]
    dim = len(x0)

    def evaluate(xs: FloatArray) -> FloatArray:
        params = x0 + xs * scale
        f = np.full(len(xs), np.inf)
        ok = (params[:, 0] > 0.02) & (params[:, 0] < 0.5) & (np.abs(params[:, 1]) < math.pi / 2)
        for j in range(4, dim):
            ok &= (params[:, j] > 0.02) & (params[:, j] < 0.5)
        if np.any(ok):
            cand = candidate_ellipsoids(initial, nose_tip, params[ok])
            f[ok] = mean_squared_distance(p, *cand, weights=w)
            if prior is not None:
                f[ok] += prior.penalty(params[ok, 0], params[ok, 4])
            if free_space is not None and len(free_space):
                depth = free_space.penetration(*cand)
                f[ok] += free_weight * np.sum(depth * depth, axis=1) / n_pts
            if use_outline and outline is not None:
                gap = outline.tangency(*cand)
                if outline_cap is not None:
                    gap = np.clip(gap, -outline_cap, outline_cap)
                f[ok] += outline_weight * np.mean(gap * gap, axis=1)
        return f

    f0 = float(evaluate(np.zeros((1, dim)))[0])
    best_x = np.zeros(dim)
    best_f = f0
    history = [math.sqrt(f0)]
    evaluations = 1
    run = 0
    converged = None
    if longest > 0:
        opts = {
            "popsize": popsize,
            "CMA_active": True,
            "seed": int(seed) if seed > 0 else 1,
            "verbose": -9,
            "maxiter": longest,
            "tolfun": 0.0,
            "tolfunhist": 0.0,
            "tolx": 0.0,
            "tolstagnation": 10**9,
            "tolflatfitness": 10**9,
            "signals_filename": "",  # never read options from a file in the working directory
        }
        es = cma.CMAEvolutionStrategy(np.zeros(dim), sigma0, opts)
        while run < longest:
            if run >= generations and float(np.max(es.stds)) < step_tol:
                break
            xs = np.asarray(es.ask())
            f = evaluate(xs)
            evaluations += len(xs)
            finite = np.where(np.isfinite(f), f, 1e6)
            es.tell(list(xs), finite.tolist())
            k = int(np.argmin(f))
            if f[k] < best_f:
                best_f = float(f[k])
                best_x = xs[k].copy()
            history.append(math.sqrt(best_f))
            run += 1
            if on_generation is not None:
                on_generation(run, math.sqrt(best_f))
        if longest > generations:
            converged = bool(float(np.max(es.stds)) < step_tol)
    params = x0 + best_x * scale
    c, r, a = candidate_ellipsoids(initial, nose_tip, params[None])
    ell = Ellipsoid.from_rotation(c[0], r[0], a[0])
    return Refinement(
        ellipsoid=ell, params=params, rmsd_history=np.asarray(history), evaluations=evaluations,
        generations=run, converged=converged,
    )  # fmt: skip
