"""The point-to-ellipsoid distance, scalar and batched: the only copy (paper §III-B, ref. [14]).

Two entry points, named as pytransform3d names its single and batched functions:

* :func:`ellipsoid_signed_distance` (points, one ellipsoid): Eberly's robust bisection below, with
  the closest points; exact to the last bits, for measuring.
* :func:`batch_ellipsoid_signed_distance` (k batches of points, k ellipsoids): a safeguarded Newton
  solution of the same secular equation, vectorised over the batches; the inner loop of the head
  fit's Active-CMA-ES (one call a generation). Tested against the bisection and brute force.

Both check their arguments (shapes, finiteness, semi-axes > 0) once, at this public boundary; the
solvers below them are unchecked.

Eberly's method
---------------

D. Eberly, "Distance from a Point to an Ellipse, an Ellipsoid, or a Hyperellipsoid" (2013).
No closed form exists. For a query point y in the first octant of an ellipsoid with semi-axes
e0 >= e1 >= e2 > 0, the closest point is x_i = r_i y_i / (s + r_i) with r_i = (e_i / e2)^2, where s
is the unique root of

    G(s) = sum_i (r_i z_i / (s + r_i))^2 - 1,   z_i = y_i / e_i,

on the interval [z2 - 1, |r z| - 1] (or [z2 - 1, 0] inside): G is strictly decreasing there, so
bisection to machine precision is robust. We bisect on q = s + 1 in [z2, |r z|] (or [z2, 1]),
which keeps full relative precision where the root nears its pole at s = -1 (a point close
to the plane of the two larger axes), where Eberly's s loses digits.

Points on a coordinate plane of the smaller axes are the degenerate cases; they reduce to the
2-D (ellipse) problem or, inside the ellipsoid near the (e0, e1)-plane, to a closed form. All of
it is vectorised over many points: the bisection runs on the still-unconverged subset until every
interval stops shrinking (typically 50-60 halvings). A coordinate below 1e-12 of its semi-axis
counts as zero, so the degenerate branches also take points numerically on a coordinate plane.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]

_MAX_HALVINGS = 1100  # more than enough for any float64 interval to collapse


def _bisect(
    s0: FloatArray, s1: FloatArray, g: Callable[[FloatArray, NDArray[np.intp]], FloatArray]
) -> FloatArray:
    """Vectorised bisection for the decreasing functions G on [s0, s1]; ``g(s, idx)`` evaluates G
    at ``s`` for the entries ``idx``. Stops per entry when the midpoint equals an end point (the
    interval cannot shrink in float64) or G is exactly 0, as Eberly's reference code does."""
    s0 = s0.copy()
    s1 = s1.copy()
    s = 0.5 * (s0 + s1)
    active = np.arange(s0.size)
    for _ in range(_MAX_HALVINGS):
        if active.size == 0:
            break
        mid = 0.5 * (s0[active] + s1[active])
        done = (mid == s0[active]) | (mid == s1[active])
        val = g(mid, active)
        s[active] = mid
        pos = val > 0
        neg = val < 0
        s0[active[pos]] = mid[pos]
        s1[active[neg]] = mid[neg]
        done |= val == 0
        active = active[~done]
    return s


def _closest_2d(e0: float, e1: float, y0: FloatArray, y1: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Closest point on the ellipse (x0/e0)^2 + (x1/e1)^2 = 1, e0 >= e1, for y0, y1 >= 0."""
    x0 = np.empty_like(y0)
    x1 = np.empty_like(y1)

    gen = (y1 > 0) & (y0 > 0)
    if np.any(gen):
        z0 = y0[gen] / e0
        z1 = y1[gen] / e1
        gval = z0 * z0 + z1 * z1 - 1.0
        r0 = (e0 / e1) ** 2
        n0 = r0 * z0
        # bisect on q = s + 1 rather than s, so that q keeps full relative precision near its pole
        q0 = z1
        q1 = np.where(gval < 0, 1.0, np.hypot(n0, z1))

        def g(q: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
            ra = n0[idx] / (q + (r0 - 1.0))
            rb = z1[idx] / q
            return ra * ra + rb * rb - 1.0

        qbar = _bisect(q0, q1, g)
        on = gval == 0
        x0[gen] = np.where(on, y0[gen], r0 * y0[gen] / (qbar + (r0 - 1.0)))
        x1[gen] = np.where(on, y1[gen], y1[gen] / qbar)

    y0zero = (y1 > 0) & ~(y0 > 0)
    x0[y0zero] = 0.0
    x1[y0zero] = e1

    y1zero = ~(y1 > 0)
    if np.any(y1zero):
        numer0 = e0 * y0[y1zero]
        denom0 = e0 * e0 - e1 * e1
        inside = numer0 < denom0
        with np.errstate(divide="ignore", invalid="ignore"):
            xde0 = np.where(inside, numer0 / np.where(denom0 > 0, denom0, 1.0), 1.0)
        x0[y1zero] = np.where(inside, e0 * xde0, e0)
        x1[y1zero] = np.where(inside, e1 * np.sqrt(np.clip(1.0 - xde0 * xde0, 0.0, None)), 0.0)
    return x0, x1


def _closest_sorted(e: FloatArray, y: FloatArray) -> FloatArray:
    """Closest points for semi-axes e0 >= e1 >= e2 and query points y >= 0 of shape (n, 3)."""
    e0, e1, e2 = (float(x) for x in e)
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    x = np.zeros_like(y)

    pos2 = y2 > 0
    gen = pos2 & (y1 > 0) & (y0 > 0)
    if np.any(gen):
        z = y[gen] / e
        gval = np.sum(z * z, axis=1) - 1.0
        r0 = (e0 / e2) ** 2
        r1 = (e1 / e2) ** 2
        n0 = r0 * z[:, 0]
        n1 = r1 * z[:, 1]
        z2 = z[:, 2]
        q0 = z2  # q = s + 1, see _closest_2d
        q1 = np.where(gval < 0, 1.0, np.sqrt(n0 * n0 + n1 * n1 + z2 * z2))
        d0, d1 = r0 - 1.0, r1 - 1.0

        def g(q: FloatArray, idx: NDArray[np.intp]) -> FloatArray:
            ra = n0[idx] / (q + d0)
            rb = n1[idx] / (q + d1)
            rc = z2[idx] / q
            return ra * ra + rb * rb + rc * rc - 1.0

        qbar = _bisect(q0, q1, g)
        on = (gval == 0)[:, None]
        xs = np.stack([r0 * y0[gen] / (qbar + d0), r1 * y1[gen] / (qbar + d1), y2[gen] / qbar], axis=1)
        x[gen] = np.where(on, y[gen], xs)

    m = pos2 & (y1 > 0) & ~(y0 > 0)  # on the (e1, e2)-plane
    if np.any(m):
        x[m, 0] = 0.0
        x[m, 1], x[m, 2] = _closest_2d(e1, e2, y1[m], y2[m])
    m = pos2 & ~(y1 > 0) & (y0 > 0)  # on the (e0, e2)-plane
    if np.any(m):
        x[m, 1] = 0.0
        x[m, 0], x[m, 2] = _closest_2d(e0, e2, y0[m], y2[m])
    m = pos2 & ~(y1 > 0) & ~(y0 > 0)  # on the e2-axis
    x[m] = (0.0, 0.0, e2)

    m = ~pos2  # on the (e0, e1)-plane
    if np.any(m):
        ym = y[m]
        denom0 = e0 * e0 - e2 * e2
        denom1 = e1 * e1 - e2 * e2
        numer0 = e0 * ym[:, 0]
        numer1 = e1 * ym[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            xde0 = np.where(denom0 > 0, numer0 / denom0, np.inf)
            xde1 = np.where(denom1 > 0, numer1 / denom1, np.inf)
            discr = 1.0 - xde0 * xde0 - xde1 * xde1
        closed = (numer0 < denom0) & (numer1 < denom1) & (discr > 0)
        xm = np.zeros_like(ym)
        if np.any(closed):
            xm[closed, 0] = e0 * xde0[closed]
            xm[closed, 1] = e1 * xde1[closed]
            xm[closed, 2] = e2 * np.sqrt(discr[closed])
        rest = ~closed
        if np.any(rest):
            xm[rest, 0], xm[rest, 1] = _closest_2d(e0, e1, ym[rest, 0], ym[rest, 1])
            xm[rest, 2] = 0.0
        x[m] = xm
    return x


def ellipsoid_signed_distance(local_points: ArrayLike, semi_axes: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Signed distance (negative inside) and closest surface point for points given in the
    ellipsoid's own frame (centre at the origin, axes along x, y, z with semi-axes a, b, c).

    Returns ``(distance, closest)`` with shapes ``(...)`` and ``(..., 3)``.
    """
    p = np.asarray(local_points, dtype=float)
    e = np.asarray(semi_axes, dtype=float)
    if e.shape != (3,) or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise KnitcapError(f"semi-axes must be three finite numbers > 0, got {e.tolist()}")
    if p.shape[-1:] != (3,):
        raise KnitcapError(f"points must have shape (..., 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise KnitcapError("points must be finite (no NaN or inf)")
    shape = p.shape[:-1]
    flat = p.reshape(-1, 3)
    order = np.argsort(-e, kind="stable")  # e0 >= e1 >= e2
    es = e[order]
    signs = np.where(flat < 0, -1.0, 1.0)
    y = np.abs(flat)[:, order]
    # A component below 1e-12 of its semi-axis is snapped to 0 (the degenerate branch): the root s
    # then sits within float64 spacing of its pole and x_i = r_i y_i / (s + r_i) would lose every
    # digit. The distance moves by at most 1e-12 * e_i (it is 1-Lipschitz in y).
    y = np.where(y < es * 1e-12, 0.0, y)
    xs = _closest_sorted(es, y)
    closest_sorted = np.empty_like(xs)
    closest_sorted[:, order] = xs
    closest = closest_sorted * signs
    dist = np.linalg.norm(flat - closest, axis=1)
    inside = np.sum((flat / e) ** 2, axis=1) < 1.0
    dist = np.where(inside, -dist, dist)
    return dist.reshape(shape), closest.reshape(*shape, 3)


# ---------------------------------------------------------------------------------------- batched
def newton_signed_distance_parts(coords: Sequence[FloatArray], e: FloatArray, iterations: int) -> FloatArray:
    """The unchecked batched solver of :func:`batch_ellipsoid_signed_distance` on the points' three
    local coordinates, each a (k, n) array in the frame of ellipsoid j with semi-axes ``e[j]`` (the
    form :mod:`knitcap.head.refine` makes them in, without an interleaved (k, n, 3) array).

    For a point y (absolute values) the closest point is x_i = e_i^2 y_i / (t + e_i^2), where
    t > -min e_i^2 is the root of F(t) = sum_i (e_i y_i / (t + e_i^2))^2 - 1, which is convex and
    decreasing there; Newton's iteration started at the lower bound max_i (e_i y_i - e_i^2) of the
    root increases monotonically to it (6-8 steps in practice)."""
    y = [np.abs(coords[i]) for i in range(3)]  # (k, n) each
    ei = [e[:, i : i + 1] for i in range(3)]  # (k, 1) each
    e2 = [x * x for x in ei]
    ey2 = [(ei[i] * y[i]) ** 2 for i in range(3)]
    emin2 = np.minimum(np.minimum(e2[0], e2[1]), e2[2])
    t = np.maximum(np.maximum(ei[0] * y[0] - e2[0], ei[1] * y[1] - e2[1]), ei[2] * y[2] - e2[2])
    t = np.maximum(t, -emin2 * (1 - 1e-12))  # a lower bound of the root
    # The iteration, in preallocated buffers (a dozen fewer temporaries per step: about 10 % of the
    # solver's time): d_i = t + e_i^2, q_i = (e_i y_i)^2 / d_i^2,
    # f = q0 + q1 + q2 - 1, f' = -2 (q0/d0 + q1/d1 + q2/d2), the step -f/f' where f > 0 and f' < 0,
    # each operation as written and in its order, so the bits are those of the plain expressions
    # (tests/test_geometry_distance.py).
    d = [np.empty_like(t) for _ in range(3)]
    q = [np.empty_like(t) for _ in range(3)]
    f, fp, tmp, step = (np.empty_like(t) for _ in range(4))
    move, falling = np.empty(t.shape, bool), np.empty(t.shape, bool)
    for _ in range(iterations):
        for i in range(3):
            np.add(t, e2[i], out=d[i])
            np.multiply(d[i], d[i], out=tmp)
            np.divide(ey2[i], tmp, out=q[i])
        np.add(q[0], q[1], out=f)
        f += q[2]
        f -= 1.0
        np.divide(q[0], d[0], out=fp)
        np.divide(q[1], d[1], out=tmp)
        fp += tmp
        np.divide(q[2], d[2], out=tmp)
        fp += tmp
        fp *= -2.0
        np.less(fp, 0, out=falling)
        np.greater(f, 0, out=move)
        move &= falling
        np.copyto(tmp, fp)
        tmp[~falling] = -1.0
        np.negative(f, out=step)
        step /= tmp
        step[~move] = 0.0
        t += step
        np.abs(t, out=tmp)
        np.maximum(tmp, 1.0, out=tmp)
        tmp *= 1e-15
        np.greater(step, tmp, out=move)
        if not move.any():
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


#: Newton steps at most (6-8 are taken in practice; the loop stops when no step moves t).
NEWTON_ITERATIONS = 60


def batch_ellipsoid_signed_distance(
    local_points: ArrayLike, semi_axes: ArrayLike, *, iterations: int = NEWTON_ITERATIONS
) -> FloatArray:
    """Signed distances (negative inside) of ``local_points`` (k, n, 3), batch j given in the frame of
    ellipsoid j with ``semi_axes[j]`` (k, 3): an array (k, n). The batched mirror of
    :func:`ellipsoid_signed_distance` (paper §III-B), by Newton's method on the same secular
    equation; it agrees with the bisection to about 1e-12 m."""
    pts = np.asarray(local_points, dtype=float)
    e = np.asarray(semi_axes, dtype=float)
    if e.ndim != 2 or e.shape[1] != 3 or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise KnitcapError(f"semi-axes must be a (k, 3) array of finite numbers > 0, got shape {e.shape}")
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[0] != e.shape[0]:
        raise KnitcapError(
            f"points must have shape ({e.shape[0]}, n, 3) for {e.shape[0]} ellipsoids, got {pts.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise KnitcapError("points must be finite (no NaN or inf)")
    return newton_signed_distance_parts([pts[..., i] for i in range(3)], e, int(iterations))
