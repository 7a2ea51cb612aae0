"""Figures of a fitted head (paper Fig. 4 and Fig. 7).

Fig. 4: the cloud with the fitted ellipsoid and its axes (u red with length a, v green with length
b, w blue with length c) in a front, a side and a diagonal back view, orthographic, in the head's
own frame turned to each view. The upper half of the ellipsoid is drawn solid, the lower dashed.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from knitcap.head.model import HeadModel

#: (title, azimuth of the viewer around the head in degrees, 0 = in front of the face, elevation).
FIG4_VIEWS = (("front", 0.0, 10.0), ("side", 90.0, 10.0), ("diagonal back", 145.0, 35.0))


def _view_basis(head: HeadModel, azimuth_deg: float, elevation_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Screen right and screen up of a viewer at the given azimuth/elevation in the head frame."""
    e = head.ellipsoid
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    # direction from the head to the viewer, in head coordinates (v = front, u = right, w = up)
    to_viewer = np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
    w_up = np.array([0.0, 0.0, 1.0])
    right = np.cross(w_up, to_viewer)
    right = right / np.linalg.norm(right)
    up = np.cross(to_viewer, right)
    up = -up if up[2] < 0 else up
    return e.directions_to_world(right), e.directions_to_world(up)


def plot_head_fit(
    head: HeadModel,
    points: ArrayLike,
    path: str | os.PathLike[str],
    *,
    views: Sequence[tuple[str, float, float]] = FIG4_VIEWS,
    max_points: int = 6000,
    margin: float = 0.05,
    title: str | None = None,
    outline: ArrayLike | None = None,
) -> None:
    """Write a Fig. 4-style figure: ``points`` (world frame) near the head with the ellipsoid and
    its axes, one panel per view; ``outline``: the head's outline points (:mod:`knitcap.head.outline`,
    the same frame), drawn as red dots: where the fit's outline should touch them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.fileio import write_bytes_atomic

    e = head.ellipsoid
    p = np.asarray(points, float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    local = e.to_local(p)
    near = np.all(np.abs(local) < e.semi_axes * 1.6 + margin, axis=1)
    p = p[near]
    if len(p) > max_points:
        p = p[np.random.default_rng(0).choice(len(p), max_points, replace=False)]
    rim = None if outline is None else np.asarray(outline, float).reshape(-1, 3)
    fig, axes = plt.subplots(1, len(views), figsize=(4.2 * len(views), 4.6))
    axes = np.atleast_1d(axes)
    lines = []
    tt = np.linspace(0, 2 * np.pi, 181)
    for lat in np.radians([-60, -30, 0, 30, 60]):
        lines.append((e.surface_points(np.full_like(tt, np.pi / 2 - lat), tt), lat))
    for lon in np.radians(np.arange(0, 180, 30)):
        pol = np.linspace(0, 2 * np.pi, 181)
        lines.append((e.surface_points(pol, np.full_like(pol, lon)), None))
    for ax, (name, az, el) in zip(axes, views, strict=False):
        right, up = _view_basis(head, az, el)
        toward = np.cross(right, up)
        depth = (p - e.center) @ toward
        ax.scatter((p - e.center) @ right, (p - e.center) @ up, s=0.8, c=depth, cmap="viridis", alpha=0.9,
                   linewidths=0)  # fmt: skip
        for pts, lat in lines:
            rel = pts - e.center
            x, y = rel @ right, rel @ up
            hgt = e.to_local(pts)[:, 2]
            if lat is None:
                ax.plot(np.where(hgt >= 0, x, np.nan), np.where(hgt >= 0, y, np.nan), color="0.35", lw=0.6)
                ax.plot(
                    np.where(hgt < 0, x, np.nan), np.where(hgt < 0, y, np.nan), color="0.35", lw=0.5, ls=":"
                )
            else:
                ax.plot(x, y, color="0.35", lw=0.6 if lat >= 0 else 0.5, ls="-" if lat >= 0 else ":")
        for col, vec, length in (("red", e.u, e.a), ("green", e.v, e.b), ("blue", e.w, e.c)):
            ax.plot([0, length * vec @ right], [0, length * vec @ up], color=col, lw=2.2)
        if head.nose_tip is not None:
            n = head.nose_tip - e.center
            ax.plot([n @ right], [n @ up], "o", color="orange", ms=4)
        if rim is not None and len(rim):
            ax.plot((rim - e.center) @ right, (rim - e.center) @ up, ".", color="red", ms=1.5,
                    label="outline points")  # fmt: skip
        ax.set_title(name)
        ax.set_aspect("equal")
        ax.set_xlabel("m")
        lim = float(np.max(e.semi_axes)) * 1.5
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
    rmsd = head.extra.get("rmsd_upper_head")
    sup = title or "head ellipsoid (u red, v green, w blue)"
    if isinstance(rmsd, float):
        sup += f"; upper-head RMSD {rmsd * 1000:.2f} mm"
    fig.suptitle(sup)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=str(path).rsplit(".", 1)[-1].lower() if "." in str(path) else "png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), path)


def plot_rmsd_history(
    histories: ArrayLike, path: str | os.PathLike[str], *, labels: Sequence[str] | None = None,
    paper_value_mm: float | None = 2.61,
) -> None:  # fmt: skip
    """Fig. 7: the RMSD (mm) of the upper-head points per generation, averaged over trials with a
    +-1 SD band, one curve per group. ``histories`` is (groups, trials, generations + 1) in metres,
    or (trials, generations + 1), a run that stopped before the longest carried on at its last value
    (its best so far)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.fileio import write_bytes_atomic

    h = np.asarray(histories, float) * 1000.0
    if h.ndim == 2:
        h = h[None]
    fig, ax = plt.subplots(figsize=(6, 4))
    gens = np.arange(h.shape[2])
    for i, g in enumerate(h):
        mean, sd = g.mean(axis=0), g.std(axis=0, ddof=1) if len(g) > 1 else np.zeros(h.shape[2])
        label = labels[i] if labels is not None else None
        line = ax.plot(gens, mean, lw=2, label=label)[0]
        ax.fill_between(gens, mean - sd, mean + sd, color=line.get_color(), alpha=0.2)
    if paper_value_mm is not None:
        ax.axhline(paper_value_mm, color="k", ls="--", lw=1, label=f"paper: {paper_value_mm} mm after 30")
    ax.set_xlabel("Active-CMA-ES generation (lambda = 8 evaluations each)")
    ax.set_ylabel("RMSD of the upper-head points (mm)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), path)


def plot_symmetry(points: ArrayLike, viewpoint: ArrayLike, path: str | os.PathLike[str]) -> None:
    """Fig. 2: (a) the range image of the head points at the best rotation, (b) the nose template,
    (c) the symmetry measure over rotations and shifts near the best, (d) the range image with the
    mirror axis and the nose tip (paper §III-A after Spreeuwers)."""
    import io
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from knitcap.fileio import write_bytes_atomic
    from knitcap.head.symmetry import (
        find_symmetry_and_nose,
        nose_template,
        range_image,
        symmetry_measure,
    )

    p = np.asarray(points, float)
    res = find_symmetry_and_nose(p, viewpoint)
    m = p.mean(axis=0)
    cell = 0.003
    img = range_image(p, res.phi, center=m, cell=cell)
    e = np.array([-math.sin(res.phi), math.cos(res.phi), 0.0])
    s_axis = float((res.plane_point - m) @ e)
    extent = (img.s0, img.s0 + img.depth.shape[1] * cell, img.z_top - img.depth.shape[0] * cell, img.z_top)
    fig, ax = plt.subplots(1, 4, figsize=(15, 4.2), gridspec_kw={"width_ratios": [1, 0.5, 1.1, 1]})
    ax[0].imshow(img.depth, cmap="viridis", extent=extent)
    ax[0].set_title("(a) range image at the best rotation")
    ax[1].imshow(nose_template(cell), cmap="viridis")
    ax[1].set_title("(b) nose template")
    ax[1].set_xticks([])
    ax[1].set_yticks([])
    phis = res.phi + np.radians(np.arange(-40, 41))
    ncol = img.depth.shape[1]
    qs = np.arange(ncol - 40, ncol + 41)
    meas = np.array([symmetry_measure(range_image(p, f, center=m, cell=cell).depth, qs) for f in phis])
    im = ax[2].imshow(
        meas,
        aspect="auto",
        origin="lower",
        cmap="magma_r",
        # imshow's extent is the outer edges of the cells: each axis's cell is a half column wide
        extent=(img.column_s(qs[0] / 2) - cell / 4, img.column_s(qs[-1] / 2) + cell / 4, -40.5, 40.5),
    )
    ax[2].plot([s_axis], [0], "c+", ms=14, mew=2)
    ax[2].set_xlabel("mirror-axis shift s (m)")
    ax[2].set_ylabel("rotation from the best (deg)")
    ax[2].set_title("(c) symmetry measure (0 = symmetric)")
    fig.colorbar(im, ax=ax[2], fraction=0.046)
    ax[3].imshow(img.depth, cmap="Greys_r", extent=extent)
    ax[3].axvline(s_axis, color="tab:blue", lw=2)
    nose_s = float((res.nose_tip - m) @ e)
    ax[3].plot([nose_s], [res.nose_tip[2]], "o", color="red", ms=7)
    ax[3].set_title(f"(d) axis and nose tip (NCC {res.ncc:.2f})")
    for a in (ax[0], ax[3]):
        a.set_xlabel("s (m)")
        a.set_ylabel("z (m)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_bytes_atomic(buf.getvalue(), path)
