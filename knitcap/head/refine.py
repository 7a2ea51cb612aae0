"""Step (e) of paper §III-B: refine (a, gamma', C_v, C_w) with Active-CMA-ES.

"The parameter tuple (a, gamma', C_v, C_w) is optimized using Active-CMA-ES. As objective function,
we use the mean squared distance of the upper head points (those lying above the old uv-plane) from
the ellipsoid." gamma' rotates the initial ellipsoid about the axis w' through the nose tip along w;
C_v and C_w then move the centre along the new v and w (within the new symmetry plane); b = c and
alpha, beta stay at their initial values.

Speed: a generation's lambda = 8 candidate ellipsoids are evaluated in one vectorised call of
:func:`batched_ellipsoid_distance`, a safeguarded Newton solution of the same secular equation as
Eberly's bisection (:mod:`knitcap.geometry.distance`): for a point y (abs. values) and semi-axes e,
the closest point is x_i = e_i^2 y_i / (t + e_i^2), where t > -min e_i^2 is the root of

    F(t) = sum_i (e_i y_i / (t + e_i^2))^2 - 1,

which is convex and decreasing there, so Newton's iteration started left of the root (at the lower
bound max_i e_i y_i - e_i^2) increases monotonically to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]

#: Scales of the CMA-ES variables (a, gamma', C_v, C_w): metres, radians, metres, metres.
PARAM_SCALE = np.array([0.01, 0.05, 0.01, 0.01])


def batched_ellipsoid_distance(local: ArrayLike, semi_axes: ArrayLike, iterations: int = 60) -> FloatArray:
    """Signed distances (negative inside) of points ``local`` (k, n, 3), each batch in the frame of
    its own ellipsoid with ``semi_axes`` (k, 3): an array (k, n). Same maths as Eberly's method."""
    pts = np.asarray(local, float)
    e = np.asarray(semi_axes, float)
    y = [np.abs(pts[..., i]) for i in range(3)]  # (k, n) each
    ei = [e[:, i : i + 1] for i in range(3)]  # (k, 1) each
    e2 = [x * x for x in ei]
    ey2 = [(ei[i] * y[i]) ** 2 for i in range(3)]
    emin2 = np.minimum(np.minimum(e2[0], e2[1]), e2[2])
    t = np.maximum(np.maximum(ei[0] * y[0] - e2[0], ei[1] * y[1] - e2[1]), ei[2] * y[2] - e2[2])
    t = np.maximum(t, -emin2 * (1 - 1e-12))  # a lower bound of the root
    for _ in range(iterations):
        d0, d1, d2 = t + e2[0], t + e2[1], t + e2[2]
        q0, q1, q2 = ey2[0] / (d0 * d0), ey2[1] / (d1 * d1), ey2[2] / (d2 * d2)
        f = q0 + q1 + q2 - 1.0
        fp = -2.0 * (q0 / d0 + q1 / d1 + q2 / d2)
        step = np.where((f > 0) & (fp < 0), -f / np.where(fp < 0, fp, -1.0), 0.0)
        t = t + step
        if not np.any(step > 1e-15 * np.maximum(1.0, np.abs(t))):
            break
    x = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            den = t + e2[i]
            x.append(np.where(den > 0, e2[i] * y[i] / den, 0.0))
    # Degenerate case (a point on the plane of the smallest axis, deep inside): the root sits at the
    # bound -min e_i^2 and that coordinate comes from the surface equation.
    m = np.argmin(e, axis=1)
    deg = (t + emin2) <= 1e-9 * emin2
    if np.any(deg):
        for i in range(3):
            sel = deg & (m[:, None] == i)
            if np.any(sel):
                others = sum((x[j] / ei[j]) ** 2 for j in range(3) if j != i)
                fill = np.broadcast_to(ei[i], sel.shape) * np.sqrt(np.clip(1.0 - others, 0.0, None))
                x[i] = np.where(sel, fill, x[i])
    dist = np.sqrt((y[0] - x[0]) ** 2 + (y[1] - x[1]) ** 2 + (y[2] - x[2]) ** 2)
    inside = (y[0] / ei[0]) ** 2 + (y[1] / ei[1]) ** 2 + (y[2] / ei[2]) ** 2 < 1.0
    return np.where(inside, -dist, dist)


@dataclass(frozen=True)
class Refinement:
    """The refined ellipsoid, the best parameters (a, gamma', C_v, C_w), the RMSD (m) of the
    objective points per generation (best so far; index 0 = the initial ellipsoid), and the count
    of objective evaluations."""

    ellipsoid: Ellipsoid
    params: FloatArray
    rmsd_history: FloatArray
    evaluations: int


def candidate_ellipsoids(
    initial: Ellipsoid, nose_tip: ArrayLike, params: ArrayLike
) -> tuple[FloatArray, ...]:
    """Centres (k, 3), rotations (k, 3, 3) and semi-axes (k, 3) for parameter rows (a, gamma', C_v,
    C_w) (k, 4): the initial ellipsoid turned by gamma' about the axis through the nose tip along w,
    moved by C_v and C_w along the new v and w, with the new a (paper §III-B)."""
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
    axes = np.stack([x[:, 0], np.full(len(x), initial.b), np.full(len(x), initial.c)], axis=1)
    return centers, rots, axes


def mean_squared_distance(
    points: ArrayLike, centers: FloatArray, rots: FloatArray, axes: FloatArray
) -> FloatArray:
    """Mean squared distance of ``points`` (n, 3) from each candidate ellipsoid: (k,)."""
    p = np.asarray(points, float)
    local = np.einsum("knj,kji->kni", p[None] - centers[:, None, :], rots)
    d = batched_ellipsoid_distance(local, axes)
    return np.mean(d * d, axis=1)


def refine_ellipsoid(
    initial: Ellipsoid,
    nose_tip: ArrayLike,
    points: ArrayLike,
    *,
    generations: int = 30,
    popsize: int = 8,
    sigma0: float = 1.0,
    seed: int = 1,
    on_generation: Callable[[int, float], None] | None = None,
) -> Refinement:
    """Active-CMA-ES (pycma, ``CMA_active``) on (a, gamma', C_v, C_w), minimising the mean squared
    distance of ``points`` (the upper-head points) from the ellipsoid (paper §III-B). The variables
    are scaled by :data:`PARAM_SCALE`; ``sigma0`` is the initial step in those units."""
    import cma

    p = np.asarray(points, float)
    if len(p) < 10:
        raise KnitcapError(f"too few upper-head points to fit the ellipsoid ({len(p)})")
    if generations < 0 or popsize < 2:
        raise KnitcapError("generations must be >= 0 and the population >= 2")
    x0 = np.array([initial.a, 0.0, 0.0, 0.0])

    def evaluate(xs: FloatArray) -> FloatArray:
        params = x0 + xs * PARAM_SCALE
        f = np.full(len(xs), np.inf)
        ok = (params[:, 0] > 0.02) & (params[:, 0] < 0.5) & (np.abs(params[:, 1]) < math.pi / 2)
        if np.any(ok):
            f[ok] = mean_squared_distance(p, *candidate_ellipsoids(initial, nose_tip, params[ok]))
        return f

    f0 = float(evaluate(np.zeros((1, 4)))[0])
    best_x = np.zeros(4)
    best_f = f0
    history = [math.sqrt(f0)]
    evaluations = 1
    if generations > 0:
        opts = {
            "popsize": popsize,
            "CMA_active": True,
            "seed": int(seed) if seed > 0 else 1,
            "verbose": -9,
            "maxiter": generations,
            "tolfun": 0.0,
            "tolfunhist": 0.0,
            "tolx": 0.0,
            "tolstagnation": 10**9,
            "tolflatfitness": 10**9,
        }
        es = cma.CMAEvolutionStrategy(np.zeros(4), sigma0, opts)
        for gen in range(generations):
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
            if on_generation is not None:
                on_generation(gen + 1, math.sqrt(best_f))
    params = x0 + best_x * PARAM_SCALE
    c, r, a = candidate_ellipsoids(initial, nose_tip, params[None])
    ell = Ellipsoid.from_rotation(c[0], r[0], a[0])
    return Refinement(ellipsoid=ell, params=params, rmsd_history=np.asarray(history), evaluations=evaluations)
