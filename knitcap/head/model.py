"""The head model and its file, ``knitcap.head/1`` (written by ``knitcap fit-head``, read by
``knitcap trajectory`` and every world).

The file is JSON::

    {"schema": "knitcap.head/1",
     "units": "m",                              # the units of every length below: "m" or "mm"
     "frame_id": "world",                       # the frame all coordinates are in
     "center": [x, y, z],                       # C
     "rotation": [[..], [..], [..]],            # head2world, columns u, v, w
     "semi_axes": [a, b, c],
     ...}                                        # other keys allowed (nose_tip, rmsd, ...)

Units: files are always written in metres with ``"units": "m"``. A file in millimetres
(``"units": "mm"``) has its centre, semi-axes, nose tip and symmetry-plane point converted to
metres on load. A file without ``units`` is read as metres: that is what every head file this
project wrote before the key existed is in. A head whose semi-axes are not those of a human head
(:data:`HUMAN_SEMI_AXIS_RANGE`, 4-20 cm) is refused on load with a line that suggests a units
mistake, so that every consumer (trajectory, rollout, learn, the console) refuses it alike.

Other keys are kept in :attr:`HeadModel.extra` and written back unchanged.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import read_json, write_json_atomic
from knitcap.geometry.ellipsoid import Ellipsoid

HEAD_SCHEMA = "knitcap.head/1"
#: Plausible semi-axes of a human head (adults and children), metres: a, b, c outside it are refused.
HUMAN_SEMI_AXIS_RANGE = (0.04, 0.20)
#: Units a head file may state, and their size in metres.
UNITS = {"m": 1.0, "mm": 0.001}


def check_human_semi_axes(semi_axes: ArrayLike, source: str = "head") -> None:
    """Refuse semi-axes (metres) outside :data:`HUMAN_SEMI_AXIS_RANGE`, with a units hint."""
    axes = np.asarray(semi_axes, float).reshape(-1)
    lo, hi = HUMAN_SEMI_AXIS_RANGE
    if np.all((axes >= lo) & (axes <= hi)):
        return
    shown = ", ".join(f"{x:.4g}" for x in axes)
    hint = ""
    if np.all(axes >= lo * 1000 / 5) and np.all(axes <= hi * 1000):
        hint = ' (they look like millimetres: say "units": "mm")'
    elif np.all(axes <= hi / 100):
        hint = " (too small: were the lengths divided twice, or given in km?)"
    raise KnitcapError(
        f"{source}: semi-axes a, b, c = {shown} m are not those of a human head "
        f"(each must lie in [{lo * 100:g}, {hi * 100:g}] cm){hint}; check the file's units"
    )


@dataclass(frozen=True)
class HeadModel:
    """The head as the policy space needs it: the ellipsoid (paper §III), and where known the nose
    tip and the face's symmetry plane (a point on it and its unit normal), all in ``frame_id``."""

    ellipsoid: Ellipsoid
    frame_id: str = "world"
    nose_tip: NDArray[np.float64] | None = None
    symmetry_plane: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"schema": HEAD_SCHEMA, "units": "m", "frame_id": self.frame_id}
        data.update(self.ellipsoid.to_dict())
        if self.nose_tip is not None:
            data["nose_tip"] = np.asarray(self.nose_tip, float).tolist()
        if self.symmetry_plane is not None:
            point, normal = self.symmetry_plane
            data["symmetry_plane"] = {
                "point": np.asarray(point, float).tolist(),
                "normal": np.asarray(normal, float).tolist(),
            }
        for key, value in self.extra.items():
            data.setdefault(key, value)
        data["units"] = "m"
        return data

    @classmethod
    def from_dict(cls, data: Any, source: str = "head file") -> HeadModel:
        if not isinstance(data, dict):
            raise KnitcapError(f"{source}: not a knitcap head (a JSON object was expected)")
        schema = data.get("schema")
        if schema != HEAD_SCHEMA:
            raise KnitcapError(f"{source}: schema is {schema!r}, expected {HEAD_SCHEMA!r}")
        units = data.get("units", "m")  # files written before the key existed are in metres
        if not isinstance(units, str) or units not in UNITS:
            raise KnitcapError(f'{source}: units must be "m" or "mm", got {units!r}')
        scale = UNITS[units]
        ellipsoid = Ellipsoid.from_dict(data)
        if scale != 1.0:
            ellipsoid = Ellipsoid.from_rotation(
                ellipsoid.center * scale, ellipsoid.head2world, ellipsoid.semi_axes * scale
            )
        check_human_semi_axes(ellipsoid.semi_axes, source)
        nose = data.get("nose_tip")
        plane = data.get("symmetry_plane")
        known = {
            "schema",
            "units",
            "frame_id",
            "center",
            "rotation",
            "semi_axes",
            "alpha",
            "beta",
            "gamma",
            "nose_tip",
            "symmetry_plane",
        }
        try:
            nose_arr = None if nose is None else np.asarray(nose, float).reshape(3) * scale
            plane_t = None
            if plane is not None:
                plane_t = (
                    np.asarray(plane["point"], float).reshape(3) * scale,
                    np.asarray(plane["normal"], float).reshape(3),
                )
        except (TypeError, ValueError, KeyError) as exc:
            raise KnitcapError(f"{source}: malformed nose_tip or symmetry_plane ({exc})") from None
        arrays = [a for a in (nose_arr, *(plane_t or ())) if a is not None]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise KnitcapError(f"{source}: nose_tip and symmetry_plane must be finite numbers")
        return cls(
            ellipsoid=ellipsoid,
            frame_id=str(data.get("frame_id", "world")),
            nose_tip=nose_arr,
            symmetry_plane=plane_t,
            extra={k: v for k, v in data.items() if k not in known},
        )

    @classmethod
    def from_semi_axes(cls, a: float, b: float, c: float, frame_id: str = "world") -> HeadModel:
        """An upright head at the origin (u = x, v = y, w = z) with semi-axes a, b, c in metres."""
        return cls(Ellipsoid.from_angles(np.zeros(3), 0.0, 0.0, 0.0, [a, b, c]), frame_id=frame_id)


def load_head(path: str | os.PathLike[str]) -> HeadModel:
    """Read a ``knitcap.head/1`` file; any problem is a one-line :class:`KnitcapError`."""
    data = read_json(path, what="head file", parse_constant=lambda name: math.nan)
    return HeadModel.from_dict(data, source=str(Path(path)))


def head_json(head: HeadModel) -> str:
    """The text of a ``knitcap.head/1`` file (indented JSON; a NaN anywhere is refused)."""
    return json.dumps(head.to_dict(), indent=2, allow_nan=False) + "\n"


def save_head(head: HeadModel, path: str | os.PathLike[str]) -> None:
    """Write a head file atomically (a crash never leaves half a file)."""
    write_json_atomic(head.to_dict(), path)
