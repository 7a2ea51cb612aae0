"""Step (c) of paper §III-A: the tilt alpha about u by a cylinder fit around the nose.

"We fit a cylinder with a fixed radius to the points within a defined region around the nose. To
this end, we vary both the shift of the cylinder along v and the rotation about u, and set alpha to
the rotation angle that minimizes the mean squared distance of the points from the cylinder."

Beyond the paper: the nose is left out of the fit (the points within :data:`NOSE_HALF_WIDTH` of
the symmetry plane and :data:`NOSE_EXCLUSION` of the tip). A nose stands 10-30 mm in front of the
face's cylinder, and how much of its ridge and underside the camera sees changes with the camera's
height, so it pulled alpha with the view. Measured on the tuning population seen from a spread of
cameras (0.7-1.3 m, 30-60 degrees: ``scripts/head_fit_tuning.py run --camera-spread``), the
largest tilt error per sensor went 11.5-12.5 -> 8.0-9.0 degrees; on the report population seen so,
25.5 / 15.0 / 23.5 -> 12.0 / 8.5 / 14.9 (docs/results/head-fit-population.md, the section "This
version: the nose left out of the tilt, ...").

The cylinder's axis lies in the symmetry plane, along w(alpha) = (0, -sin alpha, cos alpha) in the
frame (u, v, up) of the symmetry plane, passing ``shift`` metres behind the nose tip along v. The
distance of a point from it is | distance to the axis - radius |. Both parameters are searched on a
grid; the minimum found is the grid's global minimum, found by a branch and bound over blocks of the
grid that computes about 5 % of its cells (:func:`grid_argmin`: the same cell and the same bits as
the whole grid's argmin, about 6 ms where the whole grid took 41 ms on the benchmark's frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TiltResult:
    """alpha (rad; positive tilts the face upwards), the best shift (m) and its mean squared
    distance (m^2), how many points lay in the region around the nose, and how many of those were
    the nose, left out (:data:`NOSE_EXCLUSION`)."""

    alpha: float
    shift: float
    mse: float
    n_points: int
    n_nose_excluded: int = 0


def cylinder_mse(local: ArrayLike, alphas: ArrayLike, shifts: ArrayLike, radius: float) -> FloatArray:
    """Mean squared distance of points (n x 3, coordinates (u, v, up) relative to the nose tip) from
    the cylinders of fixed ``radius`` for every (alpha, shift) pair: an array (len(alphas), len(shifts))."""
    q = np.asarray(local, float)
    al = np.asarray(alphas, float)
    sh = np.asarray(shifts, float)
    out = np.empty((len(al), len(sh)))
    u2 = q[None, :, 0] ** 2  # the squared distance along the axis's normal u: the same for every alpha
    # one (shifts x points) buffer, worked in place: the arithmetic of
    # mean((sqrt(u2 + (across + shift)^2) - radius)^2) in its order (the same bits), without five
    # temporaries of that size per alpha, whose allocation cost more than the arithmetic
    buf = np.empty((len(sh), len(q)))
    for i, a in enumerate(al):
        # a point's coordinate along v(alpha), across the axis in the symmetry plane; the axis
        # passes ``shift`` behind the nose tip along v(alpha)
        across = q[:, 1] * math.cos(a) + q[:, 2] * math.sin(a)
        np.add(across[None, :], sh[:, None], out=buf)
        np.square(buf, out=buf)
        np.add(u2, buf, out=buf)
        np.sqrt(buf, out=buf)
        np.subtract(buf, radius, out=buf)
        np.square(buf, out=buf)
        out[i] = np.mean(buf, axis=1)
    return out


#: The nose left out of the tilt's fit (module docstring): the points within this distance (m) of
#: the nose tip and :data:`NOSE_HALF_WIDTH` of the symmetry plane. Chosen on the tuning population
#: against 30 mm (docs/results/head-fit-population.md); the study's noses stand 10-30 mm out.
NOSE_EXCLUSION = 0.045
#: Half the width (m) of the nose left out of the tilt's fit; not tuned on its own (only the
#: exclusion's radius was varied).
NOSE_HALF_WIDTH = 0.02

#: The branch and bound's blocks: this many alphas by this many shifts (:func:`grid_argmin`).
BLOCK = (9, 5)


def grid_argmin(
    local: ArrayLike, alphas: ArrayLike, shifts: ArrayLike, radius: float, *, block: tuple[int, int] = BLOCK
) -> tuple[int, int, float]:
    """The (i, j) of the least ``cylinder_mse(local, alphas, shifts, radius)`` and that value: what
    ``np.argmin`` over the whole grid gives (the first in C order among equal values), the same bits,
    without computing every cell.

    A branch and bound over blocks of the grid. A point's distance from the cylinder,
    d = sqrt(u^2 + (x(alpha) + shift)^2) - radius with x(alpha) = v cos(alpha) + up sin(alpha), moves by
    at most 1 per metre of shift and by at most L = max sqrt(v^2 + up^2) per radian of alpha. So over a
    block whose cells lie within ds of its centre's shift and da of its alpha, every |d| is at least
    |d at the centre| - (ds + L da), and the block's mean squared distance is at least the mean of
    max(|d| - ds - L da, 0)^2. Blocks are computed, cell by cell with :func:`cylinder_mse`'s arithmetic
    (each cell's mean is its own row's reduction: the same bits as in the whole grid), in the order of
    their bounds, until the next bound exceeds the least value found (with a relative margin of 1e-9
    against the bound's rounding)."""
    q = np.asarray(local, float)
    al = np.asarray(alphas, float)
    sh = np.asarray(shifts, float)
    na, ns = len(al), len(sh)
    if na == 0 or ns == 0 or len(q) == 0:
        raise ValueError("grid_argmin needs points, alphas and shifts")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(al)) and np.all(np.isfinite(sh))):
        return _full_grid_argmin(q, al, sh, radius)  # no bound holds; np.argmin's NaN rule
    ba, bs = max(1, int(block[0])), max(1, int(block[1]))
    u2 = q[:, 0] ** 2
    lip = float(np.max(np.hypot(q[:, 1], q[:, 2])))
    starts_a, starts_s = np.arange(0, na, ba), np.arange(0, ns, bs)
    ends_a, ends_s = np.minimum(starts_a + ba, na), np.minimum(starts_s + bs, ns)
    ca, cs = (starts_a + ends_a - 1) // 2, (starts_s + ends_s - 1) // 2  # the blocks' centre cells
    da = np.maximum(np.abs(al[starts_a] - al[ca]), np.abs(al[ends_a - 1] - al[ca]))
    ds = np.maximum(np.abs(sh[starts_s] - sh[cs]), np.abs(sh[ends_s - 1] - sh[cs]))
    across = np.cos(al[ca])[:, None] * q[None, :, 1] + np.sin(al[ca])[:, None] * q[None, :, 2]  # (A, n)
    d = np.abs(np.sqrt(u2 + (across[:, None, :] + sh[cs][None, :, None]) ** 2) - radius)  # (A, S, n)
    slack = np.maximum(d - (ds[None, :] + lip * da[:, None])[..., None], 0.0)
    bounds = np.mean(slack * slack, axis=2)  # (A, S)
    blocks = [
        (float(bounds[a, b]), int(starts_a[a]), int(ends_a[a]), int(starts_s[b]), int(ends_s[b]))
        for a in range(len(starts_a))
        for b in range(len(starts_s))
    ]
    blocks.sort(key=lambda b: (b[0], b[1], b[3]))
    best = (math.inf, -1)  # (value, flat index)
    for bound, i0, i1, j0, j1 in blocks:
        if bound > best[0] * (1.0 + 1e-9):
            break
        vals = cylinder_mse(q, al[i0:i1], sh[j0:j1], radius)
        k = int(np.argmin(vals))
        v = float(vals.flat[k])
        flat = (i0 + k // (j1 - j0)) * ns + j0 + k % (j1 - j0)
        if v < best[0] or (v == best[0] and flat < best[1]):
            best = (v, flat)
    if best[1] < 0:  # a NaN value (an infinite radius?): as np.argmin over the whole grid
        return _full_grid_argmin(q, al, sh, radius)
    return best[1] // ns, best[1] % ns, best[0]


def _full_grid_argmin(q: FloatArray, al: FloatArray, sh: FloatArray, radius: float) -> tuple[int, int, float]:
    mse = cylinder_mse(q, al, sh, radius)
    i, j = np.unravel_index(int(np.argmin(mse)), mse.shape)
    return int(i), int(j), float(mse[i, j])


def fit_tilt(
    points: ArrayLike,
    nose_tip: ArrayLike,
    normal: ArrayLike,
    *,
    radius: float = 0.08,
    region: float = 0.07,
    alpha_range_deg: float = 40.0,
    alpha_step_deg: float = 0.5,
    shift_step: float = 0.001,
    max_points: int = 1500,
    nose_exclusion: float = NOSE_EXCLUSION,
) -> TiltResult:
    """alpha by the fixed-radius cylinder fit to the points within ``region`` metres of the nose
    tip (paper §III-A), less the nose itself (the points within ``nose_exclusion`` m of the tip and
    :data:`NOSE_HALF_WIDTH` of the symmetry plane; 0: the paper's fit, the nose kept); ``normal`` is
    the symmetry plane's unit normal u (horizontal)."""
    p = np.asarray(points, float)
    nose = np.asarray(nose_tip, float)
    u = np.asarray(normal, float)
    up = np.array([0.0, 0.0, 1.0])
    u = u - (u @ up) * up
    if np.linalg.norm(u) < 1e-9:
        raise KnitcapError("the symmetry plane is horizontal; the head cannot be upright")
    u /= np.linalg.norm(u)
    v = np.cross(up, u)
    rel = p - nose
    near = np.linalg.norm(rel, axis=1) < region
    if near.sum() < 30:
        raise KnitcapError(f"too few points around the nose for the tilt fit ({int(near.sum())})")
    if not (math.isfinite(nose_exclusion) and 0.0 <= nose_exclusion < region):
        raise KnitcapError(
            f"the nose left out of the tilt fit must be 0 to {region} m (the region), got {nose_exclusion}"
        )
    sel = np.flatnonzero(near)
    n_region = len(sel)
    n_nose = 0
    if nose_exclusion > 0:
        r_sel = rel[sel]
        nose_pts = (np.abs(r_sel @ u) < NOSE_HALF_WIDTH) & (np.linalg.norm(r_sel, axis=1) < nose_exclusion)
        sel = sel[~nose_pts]
        n_nose = int(np.count_nonzero(nose_pts))
        if len(sel) < 30:
            raise KnitcapError(f"too few points beside the nose for the tilt fit ({len(sel)})")
    if len(sel) > max_points:  # an even subsample: every k-th point
        sel = sel[:: math.ceil(len(sel) / max_points)]
    local = np.stack([rel[sel] @ u, rel[sel] @ v, rel[sel] @ up], axis=1)
    alphas = np.radians(np.arange(-alpha_range_deg, alpha_range_deg + 1e-9, alpha_step_deg))
    shifts = np.arange(radius - 0.03, radius + 0.03 + 1e-12, shift_step)
    i, j, mse = grid_argmin(local, alphas, shifts, radius)
    return TiltResult(float(alphas[i]), float(shifts[j]), mse, n_region, n_nose)


def tilt_frame(normal: ArrayLike, alpha: float) -> FloatArray:
    """The head rotation (columns u, v, w) for the symmetry plane normal u (horizontal) and the tilt
    alpha about u: Rz(gamma) Rx(alpha) with beta = 0 (paper §III-A)."""
    u = np.asarray(normal, float).copy()
    u[2] = 0.0
    u /= np.linalg.norm(u)
    up = np.array([0.0, 0.0, 1.0])
    v0 = np.cross(up, u)
    c, s = math.cos(alpha), math.sin(alpha)
    v = c * v0 + s * up
    w = -s * v0 + c * up
    return np.stack([u, v, w], axis=1)
