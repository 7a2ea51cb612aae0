"""Pixels with no return beside the head are free space too (issue 14, item 3; paper §III-B).

:mod:`knitcap.head.silhouette` keeps the ellipsoid's upper half out of the rays that ended on
something seen behind the head. From the paper's set-up (a camera 45 degrees above the head,
§VII-A) the rays that graze the back of the crown travel on down and back, and often meet nothing
within the sensor's range (no wall close enough, the table's edge passed): such a pixel has no
reading, and the seen-background rays never reach the top-back of the head, where a spheroid that
is too long sticks out. On the tuning population that was the cause of the worst fits: a right face,
a visible RMSD of 2.4 mm, and a spheroid 12 mm too long whose back overhung the head's silhouette
by 2 cm where nothing had been seen.

In an organised cloud (a depth image, an organised PCD or PointCloud2) a pixel without a reading is
still a ray from the camera. Its direction comes from the pinhole model that maps the valid pixels
to their rays (a 3 x 3 matrix M with ray ~ M [col, row, 1], fitted to the valid pixels by the
direct linear transform, Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., §4.1). A pixel
without a reading is taken as free space through the head's neighbourhood only when it lies
outside the head's image region, closed (20 px) and with its holes filled, by at least
``margin_px`` pixels: a hole in the head (lost data on dark hair or specular skin) is inside that
region and never counts, nor does a notch the lost data cuts into the outline (the closing fills
it: with a 12 px closing, two such notches on the tuning population shrank the spheroid by 10-16
mm), and the band of grazing-incidence dropouts at the head's own rim is inside the margin. What stays
assumed: that a pixel without a reading beyond the head's outline saw nothing up to the head's
depth. Black hair reaching past the outline of the measured head would break it (its pixels then
look like free space), which is why this is part of ``--back silhouette`` and off with
``--back paper``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Largest mean angle (rad) between the fitted pinhole rays and the valid pixels' rays for the
#: cloud to be taken as one pinhole camera's image (a fused or stitched cloud is not).
MAX_PINHOLE_ERROR = 2e-3


def pinhole_ray_map(
    points: ArrayLike,
    pixels: ArrayLike,
    shape: tuple[int, int],
    viewpoint: ArrayLike,
    *,
    rng: np.random.Generator,
    n_fit: int = 3000,
) -> FloatArray | None:
    """The 3 x 3 matrix M with the ray of pixel (row, col) along M @ [col, row, 1], fitted to up to
    ``n_fit`` valid pixels (``points`` in the fitting frame, ``pixels`` their flat indices in the
    ``shape`` image) by the direct linear transform (Hartley & Zisserman §4.1), or None when the
    pixels' rays do not follow one pinhole camera at ``viewpoint``."""
    p = np.asarray(points, float)
    idx = np.asarray(pixels, np.int64)
    if len(p) < 50:
        return None
    take = rng.choice(len(p), size=min(n_fit, len(p)), replace=False)
    d = p[take] - np.asarray(viewpoint, float)
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm < 1e-9):
        return None
    d = d / norm[:, None]
    row, col = np.divmod(idx[take], shape[1])
    # normalise the pixel coordinates for conditioning (H & Z §4.4)
    s = 2.0 / max(shape)
    x = np.stack([(col - shape[1] / 2) * s, (row - shape[0] / 2) * s, np.ones(len(take))], axis=1)
    # d x (M x) = 0: two independent rows per pixel, linear in the 9 entries of M
    zeros = np.zeros_like(x)
    a1 = np.concatenate([zeros, -d[:, 2:3] * x, d[:, 1:2] * x], axis=1)
    a2 = np.concatenate([d[:, 2:3] * x, zeros, -d[:, 0:1] * x], axis=1)
    a3 = np.concatenate([-d[:, 1:2] * x, d[:, 0:1] * x, zeros], axis=1)
    # M's entries span the null space of that system: the eigenvector of its 9 x 9 normal matrix
    # with the least eigenvalue. The normal matrix is summed by einsum rather than by BLAS, and
    # decomposed at 9 x 9: an SVD of the whole system ran on OpenBLAS's threads, which then spin on
    # after the call (0.1 s of another core's CPU a fit, measured by scripts/head_fit_digest.py)
    a = np.concatenate([a1, a2, a3])
    _, vecs = np.linalg.eigh(np.einsum("ij,ik->jk", a, a))
    m = vecs[:, 0].reshape(3, 3)
    ray = x @ m.T
    if np.mean(np.einsum("ij,ij->i", ray, d)) < 0:
        m = -m
        ray = -ray
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    err = np.arccos(np.clip(np.einsum("ij,ij->i", ray, d), -1.0, 1.0))
    if not np.mean(err) < MAX_PINHOLE_ERROR:
        return None
    scale = np.array([[s, 0.0, -shape[1] / 2 * s], [0.0, s, -shape[0] / 2 * s], [0.0, 0.0, 1.0]])
    return m @ scale


def head_image_region(box: NDArray[np.bool_], close_px: int) -> NDArray[np.bool_]:
    """The head's image region: its pixels ``box`` (an image crop with at least ``close_px`` + 1
    pixels of room about them) closed by ``close_px`` pixels, so that the notches lost data cuts
    into the outline are inside, and with its holes filled (lost data inside the head)."""
    from scipy import ndimage

    region = ndimage.binary_closing(box, iterations=close_px, border_value=0) | box
    return np.asarray(ndimage.binary_fill_holes(region), bool)


def no_return_rays(
    points: ArrayLike,
    pixels: ArrayLike | None,
    shape: tuple[int, int] | None,
    head_index: ArrayLike,
    viewpoint: ArrayLike,
    *,
    margin_px: int = 3,
    close_px: int = 20,
    band_px: int = 24,
    beyond: float = 0.3,
    max_rays: int = 800,
    rng: np.random.Generator,
) -> FloatArray:
    """Ends of the rays (n x 3, fitting frame) of the pixels without a reading that lie outside the
    head's image region with its holes filled, by at least ``margin_px`` and at most ``band_px``
    pixels (the rays that graze the head's outline, the only ones a candidate ellipsoid can cross);
    a seeded subsample of at most ``max_rays``, each end ``beyond`` metres past the head's centroid
    along its ray. Empty for a cloud that is not one camera's organised image (``pixels`` None, or
    rays no pinhole fits)."""
    from scipy import ndimage

    if pixels is None or shape is None:
        return np.zeros((0, 3))
    p = np.asarray(points, float)
    pix = np.asarray(pixels, np.int64)
    vp = np.asarray(viewpoint, float)
    m = pinhole_ray_map(p, pix, shape, vp, rng=rng)
    if m is None:
        return np.zeros((0, 3))
    valid = np.zeros(shape, bool)
    valid.flat[pix] = True
    head = np.zeros(shape, bool)
    head.flat[pix[np.asarray(head_index, np.int64)]] = True
    # the work is done in the head's bounding box grown by the band (and the closing's reach)
    hr, hc = np.nonzero(head)
    pad = band_px + close_px + 1
    r0, r1 = max(int(hr.min()) - pad, 0), min(int(hr.max()) + pad + 1, shape[0])
    c0, c1 = max(int(hc.min()) - pad, 0), min(int(hc.max()) + pad + 1, shape[1])
    region = head_image_region(head[r0:r1, c0:c1], close_px)
    near = ndimage.binary_dilation(region, iterations=margin_px)
    band = ndimage.binary_dilation(near, iterations=max(band_px - margin_px, 1))
    free = ~valid[r0:r1, c0:c1] & band & ~near
    row, col = np.nonzero(free)
    row, col = row + r0, col + c0
    if len(row) == 0:
        return np.zeros((0, 3))
    if len(row) > max_rays:
        keep = np.sort(rng.choice(len(row), size=max_rays, replace=False))
        row, col = row[keep], col[keep]
    rays = np.stack([col, row, np.ones(len(row))], axis=1) @ m.T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    depth = np.linalg.norm(p[np.asarray(head_index, np.int64)].mean(axis=0) - vp) + beyond
    return vp + depth * rays
