"""The cloth world's heads: the analytic default head, scaled heads, the collider of a head model,
and head parameters given as JSON values (a file, its object, or a :class:`HeadModel`)."""

from __future__ import annotations

import math
import os
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.model import HeadModel
from knitcap.head.standard import STANDARD_CENTER, STANDARD_SEMI_AXES, standard_head
from knitcap.worlds.cloth.head import HeadShape, ellipsoid_head, mesh_head
from knitcap.worlds.cloth.params import ClothParams

#: The analytic default head: semi-axes (a, b, c) in metres, centre height of C above the floor
#: plane of the world frame (the standard head of :mod:`knitcap.head.standard`).
DEFAULT_SEMI_AXES = STANDARD_SEMI_AXES
DEFAULT_CENTER = STANDARD_CENTER
SHAPES = ("auto", "ellipsoid", "mannequin")


def default_head(scale: float = 1.0) -> HeadModel:
    """The analytic default head, its semi-axes times ``scale``, upright at :data:`DEFAULT_CENTER`."""
    head = standard_head(scale, frame_id="cloth")
    return HeadModel(
        ellipsoid=head.ellipsoid, frame_id="cloth", extra={"source": "knitcap.worlds.cloth", "scale": scale}
    )


def scaled_head(head: HeadModel, scale: float) -> HeadModel:
    """``head`` with its semi-axes times ``scale`` (same centre and axes); a mannequin stays one."""
    if not (math.isfinite(scale) and scale > 0):
        raise KnitcapError(f"head scale must be > 0, got {scale}")
    e = head.ellipsoid
    extra = dict(head.extra)
    if "scale" in extra:
        extra["scale"] = float(extra["scale"]) * scale
    return HeadModel(
        Ellipsoid.from_rotation(e.center, e.head2world, e.semi_axes * scale),
        frame_id=head.frame_id,
        extra=extra,
    )


def ellipse_perimeter(a: float, b: float) -> float:
    """Ramanujan's perimeter of an ellipse with semi-axes a, b."""
    h = ((a - b) / (a + b)) ** 2
    return math.pi * (a + b) * (1.0 + 3.0 * h / (10.0 + math.sqrt(4.0 - 3.0 * h)))


def is_mannequin(head: HeadModel) -> bool:
    """Whether ``head`` is the procedural mannequin's model."""
    return head.extra.get("source") == "knitcap.head.mannequin"


def head_shape(head: HeadModel, kind: str, neck_radius: float) -> HeadShape:
    """The collider of ``head``: "ellipsoid" (the ellipsoid on a neck), "mannequin" (the procedural
    mannequin's mesh at the head's scale, in the head frame) or "auto" (the mannequin for a
    mannequin head model, else the ellipsoid)."""
    if kind not in SHAPES:
        raise KnitcapError(f"head shape must be one of {', '.join(SHAPES)}, got {kind!r}")
    if kind == "auto":
        kind = "mannequin" if is_mannequin(head) else "ellipsoid"
    if kind == "ellipsoid":
        return ellipsoid_head(head.ellipsoid.semi_axes, neck_radius)
    from knitcap.head.mannequin import SEMI_AXES, mannequin_mesh

    scale = float(head.ellipsoid.b / SEMI_AXES[1])
    mesh = mannequin_mesh(scale, ears=True, neck=True, base=False, subdivisions=4)
    return mesh_head(mesh, z_min=-0.2 * scale)


def check_head(head: HeadModel, params: ClothParams) -> None:
    """Refuse a head the cloth world cannot hold a cap on (w not up; a rim not smaller than the
    girth; a rim too close to the neck)."""
    e = head.ellipsoid
    if e.w[2] < 0.7:
        raise KnitcapError("the head's w axis must point up (world +z) in the cloth world")
    girth = ellipse_perimeter(e.a, e.b)
    if params.rim_circumference >= girth:
        raise KnitcapError(
            f"the cap's rim ({100 * params.rim_circumference:.1f} cm around) is not smaller than the "
            f"head's girth ({100 * girth:.1f} cm): the cap must stretch to hold"
        )
    if params.cap_rim_radius <= params.neck_radius + 0.01:
        raise KnitcapError("the cap's rim radius must exceed the neck radius by at least 1 cm")


def head_param(value: Any, name: str) -> HeadModel | None:
    """A head parameter: a HeadModel, its JSON object, the path of a knitcap.head/1 file, or None."""
    if value is None or isinstance(value, HeadModel):
        return value
    if isinstance(value, dict):
        return HeadModel.from_dict(value, source=name)
    if isinstance(value, str | os.PathLike):
        from knitcap.head.model import load_head

        return load_head(value)
    raise KnitcapError(
        f"{name} must be a head file, its JSON object or a HeadModel, got {type(value).__name__}"
    )
