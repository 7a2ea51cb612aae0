"""Several depth frames of a still head, fused into one cloud before the fit (issue 14, item 4).

Organised frames of one camera (all H x W x 3, the same pixel grid) are fused per pixel: a pixel
is kept when it is valid in at least ``min_valid_fraction`` of the frames, and its point is the
coordinate-wise median of its valid readings. The readings of one pixel lie on the pixel's ray, so
the coordinate-wise median is the reading of median depth (for an odd count; for an even one, the
mean of the two middle ones, on the same ray): it removes the sensor's independent noise like a
median filter in time, and drops flying pixels and dropouts that appear in few frames.

Unorganised frames (or organised ones of different sizes) are stacked: their valid points are
concatenated (the fit subsamples what it evaluates, so more points cost little).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


def _valid(points: FloatArray) -> NDArray[np.bool_]:
    return np.all(np.isfinite(points), axis=-1) & np.any(points != 0.0, axis=-1)


def fuse_frames(frames: Sequence[ArrayLike], *, min_valid_fraction: float = 0.5) -> FloatArray:
    """Fuse frames (see the module docstring): (H, W, 3) with NaN where no pixel survives, or
    (n, 3) when the frames are not organised alike."""
    arrs = [np.asarray(f, float) for f in frames]
    if not arrs:
        raise KnitcapError("no frames to fuse")
    if len(arrs) == 1:
        return arrs[0]
    if not 0.0 < min_valid_fraction <= 1.0:
        raise KnitcapError(f"min_valid_fraction must lie in (0, 1], got {min_valid_fraction}")
    shapes = {a.shape for a in arrs}
    if len(shapes) == 1 and arrs[0].ndim == 3:
        stack = np.stack(arrs)  # (F, H, W, 3)
        ok = _valid(stack)
        stack = np.where(ok[..., None], stack, np.nan)
        count = ok.sum(axis=0)
        keep = count >= max(1, int(np.ceil(min_valid_fraction * len(arrs))))
        out = np.full(arrs[0].shape, np.nan)
        if np.any(keep):
            out[keep] = np.nanmedian(stack[:, keep], axis=0)
        return out
    return np.concatenate([a.reshape(-1, 3)[_valid(a.reshape(-1, 3))] for a in arrs])
