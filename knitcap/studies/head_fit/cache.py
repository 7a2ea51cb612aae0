"""What the population study does not need to compute twice: each head's mesh and truth, and each
rendered frame (issue 14, "under 10 minutes").

A head (:class:`~.subjects.Subject`) is a pure function of its spec and seed, and a frame of a
placement is a pure function of the head, the placement, the sensor and the frame's noise seed. Both
are stored under a key that is the SHA-256 of those inputs and of :func:`code_version`, the hash of
the source files that compute them (the mannequin, the scan deformations, the sensors, the camera,
the scene): a change to any of them makes new keys, so a stale entry is never read.

Frames are stored as the sensor's depth image in float32 (metres, NaN where invalid) with the
camera pose; the points are back-projected from it exactly as :func:`knitcap.head.sensors.render_depth`
does. The study always goes through that float32 image, cached or not, so that a run from a cold
cache and one from a warm cache give the same numbers to the last bit. Writes are atomic
(:mod:`knitcap.fileio`); an entry that cannot be read (torn by a kill, another version of NumPy)
is computed again.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import asdict
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.fileio import write_bytes_atomic

FloatArray = NDArray[np.float64]

#: The modules whose source decides a head's mesh and truth, or a rendered frame.
SOURCES = (
    "knitcap/head/mannequin.py",
    "knitcap/head/sensors.py",
    "knitcap/head/camera.py",
    "knitcap/head/scene.py",
    "knitcap/geometry/distance.py",
    "knitcap/geometry/ellipsoid.py",
    "knitcap/studies/head_fit/subjects.py",
    "knitcap/studies/head_fit/paper.py",
)


@cache
def code_version() -> str:
    """The SHA-256 (hex, 16 digits) of the sources in :data:`SOURCES` and the library versions
    that render (trimesh, embree, NumPy)."""
    import importlib.metadata as md

    root = Path(__file__).resolve().parents[3]
    h = hashlib.sha256()
    for rel in SOURCES:
        h.update(rel.encode())
        h.update((root / rel).read_bytes())
    for dist in ("numpy", "trimesh", "embreex", "scipy"):
        try:
            h.update(f"{dist}={md.version(dist)}".encode())
        except md.PackageNotFoundError:
            h.update(f"{dist}=none".encode())
    return h.hexdigest()[:16]


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/knitcap/head-fit`` (``~/.cache/knitcap/head-fit`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "knitcap" / "head-fit"


def key_of(*parts: Any) -> str:
    """The cache key of ``parts`` (JSON-able values) under this code version."""
    text = json.dumps([code_version(), *parts], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class StudyCache:
    """A folder of cached heads and frames (``root=None``: nothing is stored, everything computed)."""

    def __init__(self, root: str | os.PathLike[str] | None) -> None:
        self.root = None if root is None else Path(root)
        self.hits = 0
        self.misses = 0

    def _path(self, kind: str, key: str) -> Path | None:
        return None if self.root is None else self.root / kind / key[:2] / f"{key}.npz"

    def load(self, kind: str, key: str, required: Iterable[str] = ()) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key`` (None: not stored, unreadable, or without one of the
        ``required`` arrays: the caller then computes the entry again and stores it over)."""
        p = self._path(kind, key)
        if p is None or not p.is_file():
            self.misses += 1
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error):
            out = None
        if out is None or any(k not in out for k in required):
            self.misses += 1
            return None
        self.hits += 1
        return out

    def store(self, kind: str, key: str, arrays: dict[str, np.ndarray]) -> None:
        """Store ``arrays`` under ``key`` (atomically; nothing without a root)."""
        p = self._path(kind, key)
        if p is None:
            return
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        write_bytes_atomic(buf.getvalue(), p)


@cache
def file_digest(path: str) -> str:
    """The SHA-256 of a file's bytes (the scan a deformed head is made of)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def spec_key(spec: Any, seed: int, source: str = "") -> str:
    """The key of a head (its spec, truth seed and, for a scan, the scan file's digest)."""
    return key_of("subject", asdict(spec), int(seed), source)


def frame_key(subject_key: str, placement: Any, sensor: str, k: int) -> str:
    """The key of frame ``k`` (noise seed ``placement.seed + k``) of a placement by ``sensor``. A
    placement seen from the paper's camera has the key it had before the camera could vary (its
    camera fields left out), so that the frames cached then are found again."""
    fields = asdict(placement)
    if getattr(placement, "default_camera", False):
        fields.pop("camera_distance_m", None)
        fields.pop("camera_elevation_deg", None)
    return key_of("frame", subject_key, fields, sensor, int(k))
