"""The head ellipsoid of paper §III.

Frames
------
The ellipsoid's own frame, ``head``, has its origin at the centre C and its axes along the unit
vectors u, v, w (right-handed, u = v x w). In the head model of the paper u runs from ear to ear
(towards the head's right), v from the back of the head to the face and w upwards. The rotation
``head2world`` has u, v, w as its columns, so that a point with head coordinates ``x`` lies at
``C + head2world @ x`` in the world (camera or robot) frame.

Angles (paper §III)
-------------------
"The angles of rotation w.r.t. an extrinsic coordinate system about the intrinsic axes are
denoted by alpha (about u), beta (about v), and gamma (about w) and applied in reverse order."
Intrinsic rotations applied in the order gamma (about w), then beta (about the new v), then alpha
(about the newest u) compose to

    head2world = Rz(gamma) @ Ry(beta) @ Rx(alpha),

which is scipy's intrinsic ``"ZYX"`` Euler sequence with angles ``(gamma, beta, alpha)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


def _as_vector(x: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise KnitcapError(f"{name} must have {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise KnitcapError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def rotation_from_angles(alpha: float, beta: float, gamma: float) -> FloatArray:
    """``head2world`` from the paper's angles: Rz(gamma) Ry(beta) Rx(alpha) (§III)."""
    return Rotation.from_euler("ZYX", [gamma, beta, alpha]).as_matrix()


def angles_from_rotation(head2world: ArrayLike) -> tuple[float, float, float]:
    """The paper's (alpha, beta, gamma) of a rotation matrix; the inverse of
    :func:`rotation_from_angles` for |beta| < pi/2."""
    gamma, beta, alpha = Rotation.from_matrix(np.asarray(head2world, float)).as_euler("ZYX")
    return float(alpha), float(beta), float(gamma)


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid with centre C, unit axes u, v, w (columns of ``head2world``) and semi-axes
    a, b, c along them (paper §III). Frozen; arrays are read-only copies."""

    center: FloatArray
    head2world: FloatArray
    semi_axes: FloatArray
    _inv: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        center = _as_vector(self.center, 3, "center")
        axes = _as_vector(self.semi_axes, 3, "semi_axes")
        if np.any(axes <= 0):
            raise KnitcapError(f"semi-axes must be > 0 m, got {axes.tolist()}")
        rot = np.asarray(self.head2world, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise KnitcapError("rotation must be a finite 3 x 3 matrix (columns u, v, w)")
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
            raise KnitcapError("rotation must be orthonormal and right-handed (columns u, v, w)")
        # Re-orthonormalise so that downstream maths sees an exact rotation.
        rot = Rotation.from_matrix(rot).as_matrix()
        for name, arr in (("center", center), ("head2world", rot), ("semi_axes", axes)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_inv", rot.T.copy())

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_angles(
        cls,
        center: ArrayLike,
        alpha: float,
        beta: float,
        gamma: float,
        semi_axes: ArrayLike,
    ) -> Ellipsoid:
        """Build from C, the paper's (alpha, beta, gamma) and (a, b, c)."""
        return cls(
            np.asarray(center, float), rotation_from_angles(alpha, beta, gamma), np.asarray(semi_axes, float)
        )

    @classmethod
    def from_rotation(cls, center: ArrayLike, head2world: ArrayLike, semi_axes: ArrayLike) -> Ellipsoid:
        """Build from C, a rotation matrix with columns u, v, w, and (a, b, c)."""
        return cls(np.asarray(center, float), np.asarray(head2world, float), np.asarray(semi_axes, float))

    # ------------------------------------------------------------------ properties
    @property
    def u(self) -> FloatArray:
        return self.head2world[:, 0]

    @property
    def v(self) -> FloatArray:
        return self.head2world[:, 1]

    @property
    def w(self) -> FloatArray:
        return self.head2world[:, 2]

    @property
    def a(self) -> float:
        return float(self.semi_axes[0])

    @property
    def b(self) -> float:
        return float(self.semi_axes[1])

    @property
    def c(self) -> float:
        return float(self.semi_axes[2])

    @property
    def angles(self) -> tuple[float, float, float]:
        """(alpha, beta, gamma) in the paper's convention."""
        return angles_from_rotation(self.head2world)

    # ------------------------------------------------------------------ frames
    def to_local(self, points: ArrayLike) -> FloatArray:
        """World points (..., 3) to head-frame coordinates (..., 3)."""
        p = np.asarray(points, dtype=float)
        return (p - self.center) @ self.head2world

    def to_world(self, local: ArrayLike) -> FloatArray:
        """Head-frame coordinates (..., 3) to world points (..., 3)."""
        x = np.asarray(local, dtype=float)
        return x @ self.head2world.T + self.center

    def directions_to_world(self, local: ArrayLike) -> FloatArray:
        """Head-frame direction vectors (..., 3) to world directions."""
        return np.asarray(local, dtype=float) @ self.head2world.T

    # ------------------------------------------------------------------ geometry
    def implicit(self, points: ArrayLike) -> FloatArray:
        """(x/a)^2 + (y/b)^2 + (z/c)^2 - 1 of world points: < 0 inside, 0 on, > 0 outside."""
        x = self.to_local(points) / self.semi_axes
        return np.sum(x * x, axis=-1) - 1.0

    def normal(self, points: ArrayLike) -> FloatArray:
        """Outward unit normal of the level surface through each world point (the surface normal
        for points on the ellipsoid)."""
        x = self.to_local(points)
        g = x / self.semi_axes**2
        norm = np.linalg.norm(g, axis=-1, keepdims=True)
        if np.any(norm == 0):
            raise KnitcapError("the normal is undefined at the centre of the ellipsoid")
        return self.directions_to_world(g / norm)

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        """Signed Euclidean distance of world points to the surface (negative inside), by Eberly's
        robust method (paper §III-B, ref. [14]); see :mod:`knitcap.geometry.distance`."""
        from knitcap.geometry.distance import ellipsoid_signed_distance

        return ellipsoid_signed_distance(self.to_local(points), self.semi_axes)[0]

    def closest_points(self, points: ArrayLike) -> FloatArray:
        """The closest surface point to each world point (Eberly's method)."""
        from knitcap.geometry.distance import ellipsoid_signed_distance

        return self.to_world(ellipsoid_signed_distance(self.to_local(points), self.semi_axes)[1])

    def surface_points(self, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
        """Points on the surface at standard spherical angles (polar ``theta`` from +w, azimuth
        ``phi`` from +u in the uv-plane); for sampling and drawing."""
        t = np.asarray(theta, float)
        p = np.asarray(phi, float)
        local = np.stack(
            [self.a * np.sin(t) * np.cos(p), self.b * np.sin(t) * np.sin(p), self.c * np.cos(t)],
            axis=-1,
        )
        return self.to_world(local)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        alpha, beta, gamma = self.angles
        return {
            "center": self.center.tolist(),
            "rotation": self.head2world.tolist(),
            "semi_axes": self.semi_axes.tolist(),
            "alpha": alpha,
            "beta": beta,
            "gamma": gamma,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Ellipsoid:
        try:
            center = data["center"]
            rotation = data["rotation"]
            semi_axes = data["semi_axes"]
        except (KeyError, TypeError) as exc:
            raise KnitcapError(f"ellipsoid needs center, rotation and semi_axes; missing {exc}") from None
        try:
            return cls.from_rotation(
                np.asarray(center, float), np.asarray(rotation, float), np.asarray(semi_axes, float)
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, KnitcapError):
                raise
            raise KnitcapError(f"ellipsoid fields are not numeric arrays: {exc}") from None
