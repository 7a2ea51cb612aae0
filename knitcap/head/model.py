"""The head model and its file, ``knitcap.head/1`` (written by ``knitcap fit-head``, read by
``knitcap trajectory`` and every world).

The file is JSON::

    {"schema": "knitcap.head/1",
     "frame_id": "world",                       # the frame all coordinates are in
     "center": [x, y, z],                       # C, metres
     "rotation": [[..], [..], [..]],            # head2world, columns u, v, w
     "semi_axes": [a, b, c],                    # metres
     ...}                                        # other keys allowed (nose_tip, rmsd, ...)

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
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import write_json_atomic
from knitcap.geometry.ellipsoid import Ellipsoid

HEAD_SCHEMA = "knitcap.head/1"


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
        data: dict[str, Any] = {"schema": HEAD_SCHEMA, "frame_id": self.frame_id}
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
        return data

    @classmethod
    def from_dict(cls, data: Any, source: str = "head file") -> HeadModel:
        if not isinstance(data, dict):
            raise KnitcapError(f"{source}: not a knitcap head (a JSON object was expected)")
        schema = data.get("schema")
        if schema != HEAD_SCHEMA:
            raise KnitcapError(f"{source}: schema is {schema!r}, expected {HEAD_SCHEMA!r}")
        ellipsoid = Ellipsoid.from_dict(data)
        nose = data.get("nose_tip")
        plane = data.get("symmetry_plane")
        known = {
            "schema",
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
            nose_arr = None if nose is None else np.asarray(nose, float).reshape(3)
            plane_t = None
            if plane is not None:
                plane_t = (
                    np.asarray(plane["point"], float).reshape(3),
                    np.asarray(plane["normal"], float).reshape(3),
                )
        except (TypeError, ValueError, KeyError) as exc:
            raise KnitcapError(f"{source}: malformed nose_tip or symmetry_plane ({exc})") from None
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
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise KnitcapError(f"head file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KnitcapError(f"cannot read head file {p}: {exc}") from None
    try:
        data = json.loads(text, parse_constant=lambda name: math.nan)
    except json.JSONDecodeError as exc:
        raise KnitcapError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return HeadModel.from_dict(data, source=str(p))


def save_head(head: HeadModel, path: str | os.PathLike[str]) -> None:
    """Write a head file atomically (a crash never leaves half a file)."""
    write_json_atomic(head.to_dict(), path)
