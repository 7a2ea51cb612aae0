"""Step (a) of paper §III-A: "we extract those points which belong to the head by detecting the
biggest connected region of points in a predefined area".

The predefined area (region of interest) is a box in the fitting frame (+z up); by default it is
everything within ``max_range`` of the viewpoint above the supporting table, whose height is found
as the densest horizontal slab of points. Connectivity is 26-neighbourhood on a voxel grid
(``voxel`` metres, 1 cm by default). The head is the top ``head_height`` of the biggest region (the
neck, base and table below it are cut off), together with the sizeable regions stacked on it
(:func:`stacked_regions`): a sensor that loses the data in the shadow under the chin (active
stereo, holes) cuts the head off the shoulders, and the shoulders are then the biggest region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from knitcap.errors import KnitcapError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Segmentation:
    """Indices into the input of the head points, and what was found on the way."""

    head_index: NDArray[np.intp]
    roi_index: NDArray[np.intp]
    table_z: float | None
    n_regions: int


def find_table_height(
    points: ArrayLike, *, bin_size: float = 0.005, min_fraction: float = 0.15
) -> float | None:
    """The height of the dominant horizontal surface: the densest ``bin_size`` slab of heights
    (z), if it holds at least ``min_fraction`` of the points and is not the top of the cloud."""
    z = np.asarray(points, float)[:, 2]
    if len(z) < 100:
        return None
    lo, hi = float(z.min()), float(z.max())
    if hi - lo < 4 * bin_size:
        return None
    counts, edges = np.histogram(z, bins=max(1, int(np.ceil((hi - lo) / bin_size))), range=(lo, hi))
    # A slab of three bins, so that a slightly noisy plane is not split.
    slab = np.convolve(counts, np.ones(3), mode="same")
    k = int(np.argmax(slab))
    if slab[k] < min_fraction * len(z):
        return None
    zk = 0.5 * (edges[k] + edges[k + 1])
    if np.mean(z > zk + 0.05) < 0.02:  # nothing stands on it
        return None
    sel = np.abs(z - zk) < 1.5 * bin_size
    return float(np.median(z[sel]))


def parse_roi(text: str) -> tuple[float, float, float, float, float, float]:
    """``"xmin,xmax,ymin,ymax,zmin,zmax"`` (metres, the fitting frame) to a tuple."""
    try:
        vals = [float(t) for t in text.split(",")]
    except ValueError:
        raise KnitcapError(f"roi must be xmin,xmax,ymin,ymax,zmin,zmax in metres, got {text!r}") from None
    if len(vals) != 6 or not all(np.isfinite(vals)) or any(vals[2 * i] >= vals[2 * i + 1] for i in range(3)):
        raise KnitcapError(f"roi must be xmin,xmax,ymin,ymax,zmin,zmax with each min < max, got {text!r}")
    return tuple(vals)  # type: ignore[return-value]


def connected_regions(points: ArrayLike, voxel: float = 0.01) -> NDArray[np.intp]:
    """A region label (0, 1, ...) for each point: points are connected when their voxels touch
    (26-neighbourhood). Labels are ordered by region size, 0 the biggest."""
    from scipy import ndimage

    p = np.asarray(points, float)
    if len(p) == 0:
        return np.zeros(0, dtype=np.intp)
    ijk = np.floor((p - p.min(axis=0)) / voxel).astype(np.intp)
    shape = ijk.max(axis=0) + 1
    if np.prod(shape) > 60_000_000:
        span = float(np.max(np.ptp(p, axis=0)))
        raise KnitcapError(
            f"the region of interest is {span:.0f} m across, too large to search for a head "
            "(is the cloud in millimetres? use --units mm; or give a smaller --roi)"
        )
    grid = np.zeros(shape, dtype=bool)
    grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    lab = labels[ijk[:, 0], ijk[:, 1], ijk[:, 2]] - 1
    sizes = np.bincount(lab, minlength=n)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty(n, dtype=np.intp)
    rank[order] = np.arange(n)
    return rank[lab]


def stacked_regions(
    points: ArrayLike, labels: ArrayLike, *, min_fraction: float = 0.2, min_points: int = 300
) -> NDArray[np.intp]:
    """The labels of the object the biggest region (label 0) belongs to: region 0 and every region
    of at least ``min_fraction`` of its points (and ``min_points``) that rises above its top and
    whose horizontal centre lies over it (within its x-y bounding box, 5 cm margin): a head cut off
    from its shoulders by a band of lost data stands on them."""
    p = np.asarray(points, float)
    lab = np.asarray(labels, dtype=np.intp)
    base = p[lab == 0]
    if len(base) == 0:
        return np.zeros(1, dtype=np.intp)
    lo, hi = base[:, :2].min(axis=0) - 0.05, base[:, :2].max(axis=0) + 0.05
    top = float(base[:, 2].max())
    sizes = np.bincount(lab)
    keep = [0]
    for k in np.flatnonzero(sizes >= max(min_points, min_fraction * len(base))):
        if k == 0:
            continue
        q = p[lab == k]
        c = q[:, :2].mean(axis=0)
        if float(q[:, 2].max()) > top and np.all(c >= lo) and np.all(c <= hi):
            keep.append(int(k))
    return np.array(keep, dtype=np.intp)


def segment_head(
    points: ArrayLike,
    viewpoint: ArrayLike = (0.0, 0.0, 0.0),
    *,
    roi: tuple[float, float, float, float, float, float] | None = None,
    max_range: float = 2.0,
    table_clearance: float = 0.04,
    voxel: float = 0.01,
    head_height: float = 0.28,
    min_points: int = 300,
) -> Segmentation:
    """Find the head points (paper §III-A): the biggest connected region in the region of interest
    with the regions stacked on it (:func:`stacked_regions`), cut to its top ``head_height``
    metres. Raises :class:`KnitcapError` when there is no head."""
    p = np.asarray(points, float)
    vp = np.asarray(viewpoint, float)
    if roi is not None:
        lo = np.array(roi[0::2])
        hi = np.array(roi[1::2])
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        table_z = None
    else:
        inside = np.linalg.norm(p - vp, axis=1) <= max_range
        table_z = find_table_height(p[inside])
        if table_z is not None:
            inside &= p[:, 2] > table_z + table_clearance
    roi_index = np.flatnonzero(inside)
    if len(roi_index) < min_points:
        span = float(np.max(np.ptp(p, axis=0))) if len(p) else 0.0
        hint = f"; the cloud spans {span:.0f} m: is it in millimetres? use --units mm" if span > 20 else ""
        raise KnitcapError(
            f"no head in the region of interest: {len(roi_index)} points there (need {min_points}){hint}"
        )
    labels = connected_regions(p[roi_index], voxel)
    region = roi_index[np.isin(labels, stacked_regions(p[roi_index], labels, min_points=min_points))]
    top = float(p[region, 2].max())
    head = region[p[region, 2] >= top - head_height]
    if len(head) < min_points:
        raise KnitcapError(
            f"no head in the region of interest: the biggest region has only {len(head)} points"
        )
    ext = np.ptp(p[head], axis=0)
    if ext.max() > 1.0:
        raise KnitcapError(
            f"the biggest region in the region of interest is {ext.max():.1f} m across, not a head "
            "(is the cloud in millimetres? use --units mm; or give --roi)"
        )
    if ext.max() < 0.05:
        raise KnitcapError(
            f"the biggest region in the region of interest is only {ext.max() * 100:.1f} cm across"
        )
    return Segmentation(
        head_index=head, roi_index=roi_index, table_z=table_z, n_regions=int(labels.max()) + 1
    )
