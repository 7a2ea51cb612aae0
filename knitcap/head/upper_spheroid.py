"""The paper's spheroid of a fitted head: the oblate spheroid (b = c) nearest the upper surface of a
triaxial head ellipsoid (issue 14, item 3).

Why. The paper's model ties the head's length to its height (b = c). A head is rarely so: the
study's procedural heads (ANSUR II ranges) have half their length and their height differing by -18
to +14 mm. Refined directly as a spheroid, the fit meets that difference where the camera sees it,
at the front, the top and the outline's top-back, and the single b = c that explains those came out
away from the spheroid best for the whole upper head, the unseen back included: on seed 2 of the
report population (the version before this one) the per-head medians of b - best b ranged from -4.4
to +6.7 mm (per sensor), correlated 0.71-0.74 with the head's height minus its half length (a tall
head got too long a b, a long one too short). The refinement (:mod:`knitcap.head.refine`) therefore
fits b and c apart (``triaxial``), which the front, the top and the outline determine together, and
the spheroid is then taken from that triaxial surface here, by least squares over the part a cap
covers.

What. :func:`upper_spheroid` samples the ellipsoid's surface above the plane :data:`UPPER_CUT`
above the nose tip (along the head's up axis w), each sample weighted by the surface area it stands
for, and fits the spheroid that minimises the area-weighted mean squared distance (Eberly's signed
distance, scipy's trust-region least squares). The result keeps the ellipsoid's symmetry plane: the
upper surface of a triaxial ellipsoid is mirror symmetric about its u = 0 plane, so its best
spheroid's centre lies in that plane and its axis u is the plane's normal; the free parameters are
the centre's v and w, a and b (a turn about u leaves a spheroid with b = c unchanged). A spheroid
(b = c) is returned unchanged (to the solver's tolerance), whatever the cut.

The surface is sampled on the unit sphere's Fibonacci lattice mapped to the ellipsoid (x -> diag(a,
b, c) x); a sample's weight is the area element of that map, |diag(bc, ac, ab) n| for the unit
normal n of the sphere's point (the sphere's lattice is area-uniform), so that the weighted samples
stand for the surface by its area as the study's truth samples do.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid

FloatArray = NDArray[np.float64]

#: The upper head starts this far (m) above the nose tip, along the head's up axis: the part of the
#: head a cap covers, and the part the study's truth RMSD is measured on (issue 14).
UPPER_CUT = 0.03
#: Samples of the whole ellipsoid surface (about half lie above the cut).
SAMPLES = 1200
#: The forward-difference steps of the least squares' Jacobian (m).
STEPS = np.full(4, 1e-6)


def fibonacci_sphere(n: int) -> FloatArray:
    """``n`` nearly evenly spread unit vectors (the Fibonacci lattice): (n, 3)."""
    if n < 1:
        raise KnitcapError(f"the lattice needs at least one point, got {n}")
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    t = math.pi * (1.0 + math.sqrt(5.0)) * i
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(t), r * np.sin(t), z], axis=1)


def surface_samples(semi_axes: ArrayLike, n: int = SAMPLES) -> tuple[FloatArray, FloatArray]:
    """Points on the ellipsoid with ``semi_axes`` (its own frame) and the area each stands for
    (m^2, summing to the surface area up to the lattice's error): ((n, 3), (n,))."""
    e = np.asarray(semi_axes, float)
    if e.shape != (3,) or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise KnitcapError(f"semi-axes must be three finite numbers > 0, got {e.tolist()}")
    s = fibonacci_sphere(n)
    pts = s * e
    scale = np.sqrt(
        (e[1] * e[2] * s[:, 0]) ** 2 + (e[0] * e[2] * s[:, 1]) ** 2 + (e[0] * e[1] * s[:, 2]) ** 2
    )
    return pts, scale * (4.0 * math.pi / n)


def upper_spheroid(
    ellipsoid: Ellipsoid, nose_tip: ArrayLike, *, cut: float = UPPER_CUT, samples: int = SAMPLES
) -> tuple[Ellipsoid, float]:
    """The oblate spheroid (b = c) nearest, by area-weighted least squares, the surface of
    ``ellipsoid`` above the plane ``cut`` (m) above ``nose_tip`` along its up axis w (see the
    module docstring), and the weighted RMS distance (m) of that surface from it."""
    from scipy.optimize import least_squares

    from knitcap.geometry.distance import NEWTON_ITERATIONS, newton_signed_distance_parts

    if not (math.isfinite(cut) and abs(cut) < 1.0):
        raise KnitcapError(f"the upper head's cut must be a finite height in metres, got {cut}")
    nose = np.asarray(nose_tip, float)
    if nose.shape != (3,) or not np.all(np.isfinite(nose)):
        raise KnitcapError("the nose tip must be three finite numbers")
    pts, area = surface_samples(ellipsoid.semi_axes, samples)
    level = float(ellipsoid.head2world[:, 2] @ (nose - ellipsoid.center)) + cut
    keep = pts[:, 2] >= level
    if np.count_nonzero(keep) < 20:
        raise KnitcapError(
            f"the ellipsoid has no upper head to fit: {1000 * cut:.0f} mm above the nose tip lies at "
            f"{1000 * level:.0f} mm above its centre, its top at {1000 * ellipsoid.c:.0f} mm"
        )
    pts, area = pts[keep], area[keep]
    sw = np.sqrt(area / area.mean())

    def distances(xs: FloatArray) -> FloatArray:
        # (k, n): the samples' signed distances from k spheroids (rows cy, cz, a, b), all in one
        # call of the batched solver the refinement uses
        ry, rz = pts[None, :, 1] - xs[:, 0:1], pts[None, :, 2] - xs[:, 1:2]
        local = [np.broadcast_to(pts[None, :, 0], ry.shape), ry, rz]
        axes = np.abs(np.stack([xs[:, 2], xs[:, 3], xs[:, 3]], axis=1))
        return newton_signed_distance_parts(local, axes, NEWTON_ITERATIONS) * sw

    def resid(x: FloatArray) -> FloatArray:
        return distances(x[None])[0]

    def jac(x: FloatArray) -> FloatArray:
        # forward differences, all four columns in one batched call
        xs = np.vstack([x, x + np.diag(STEPS)])
        d = distances(xs)
        return ((d[1:] - d[0]) / STEPS[:, None]).T

    e = ellipsoid.semi_axes
    x0 = np.array([0.0, 0.0, e[0], 0.5 * (e[1] + e[2])])
    sol = least_squares(resid, x0, jac=jac, x_scale=0.01, method="trf")
    cy, cz, a, b = sol.x
    center = ellipsoid.center + ellipsoid.head2world @ np.array([0.0, cy, cz])
    out = Ellipsoid.from_rotation(center, ellipsoid.head2world, [abs(a), abs(b), abs(b)])
    return out, float(np.sqrt(np.mean(sol.fun**2)))


def head_spheroid(ellipsoid: Ellipsoid, nose_tip: ArrayLike) -> tuple[Ellipsoid, float]:
    """The spheroid of a fitted triaxial head and the cut used (m above the nose tip along w):
    :func:`upper_spheroid` above :data:`UPPER_CUT`, or, where the ellipsoid reaches too little above
    that (a head whose top the fit placed within a few centimetres of the nose), above its centre."""
    try:
        return upper_spheroid(ellipsoid, nose_tip)[0], UPPER_CUT
    except KnitcapError:
        cut = -float(ellipsoid.head2world[:, 2] @ (np.asarray(nose_tip, float) - ellipsoid.center))
        return upper_spheroid(ellipsoid, nose_tip, cut=cut)[0], cut
