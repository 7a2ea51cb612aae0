"""Take one tuning-population fit apart (docs/results/head-fit-population.md, "Where the accuracy
was lost"): the fitted and the best spheroid, where the true surface lies off the fit, the cloud's
coverage of the head, and both spheroids against the seen-background and the no-return rays.

Run: ``python docs/results/head-fit-tuning/diagnose.py HEAD PLACEMENT SENSOR`` (e.g. tm00 1
kinect1); heads and frames come from the study's cache (default folder)."""

from __future__ import annotations

import math
import sys

import numpy as np

from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.no_return import no_return_rays
from knitcap.head.pipeline import fit_head, upper_head_mask
from knitcap.head.refine import mean_squared_distance
from knitcap.head.segment import segment_head
from knitcap.head.silhouette import FreeSpace, free_space_rays
from knitcap.studies.head_fit import default_scan_path
from knitcap.studies.head_fit.cache import StudyCache, default_cache_dir
from knitcap.studies.head_fit.population import placements
from knitcap.studies.head_fit.study import PopulationSettings, specs_of
from knitcap.studies.head_fit.subjects import build_subject
from knitcap.studies.head_fit.trials import _truth_in_world, render


def main(name: str, index: int, sensor: str) -> None:
    cache = StudyCache(default_cache_dir())
    s = PopulationSettings(
        population="tuning", mannequins=6, scans=4, placements=3, away=0, scan_path=str(default_scan_path())
    )
    specs = specs_of(s)
    idx = [x.name for x in specs].index(name)
    subj = build_subject(specs[idx], s.scan_path, seed=idx, cache=cache)
    pl = placements(idx, s.placements, s.away, s.seed, s.population)[index]
    f, pts = render(subj, pl, sensor, 1, cache)
    upper_t, _, _ = _truth_in_world(subj, f.mesh2world)
    pc = cloud_from_points(pts[0], viewpoint=f.viewpoint)
    e = fit_head(pc).ellipsoid
    m2w = f.mesh2world
    best = Ellipsoid.from_rotation(
        m2w[:3, :3] @ subj.best.center + m2w[:3, 3], m2w[:3, :3] @ subj.best.head2world, subj.best.semi_axes
    )

    def rms(ell: Ellipsoid, p: np.ndarray) -> float:
        return 1000 * float(np.sqrt(np.mean(ell.signed_distance(p) ** 2)))

    print("fitted a, b, c mm", np.round(e.semi_axes * 1000, 1), " best", np.round(best.semi_axes * 1000, 1))
    print(
        "fit centre - best centre, head frame (x right, y face, z up) mm",
        np.round((e.center - best.center) @ m2w[:3, :3] * 1000, 1),
    )
    print(f"true upper-head RMSD: fit {rms(e, upper_t):.2f} mm, best {rms(best, upper_t):.2f} mm")
    seg = segment_head(pc.points, pc.viewpoint)
    head = pc.points[seg.head_index]
    up = head[upper_head_mask(head, e)]
    seen = free_space_rays(pc.points, seg.head_index, pc.viewpoint, rng=np.random.default_rng([1, 1]))
    nr_all = no_return_rays(
        pc.points,
        pc.pixels,
        pc.image_shape,
        seg.head_index,
        pc.viewpoint,
        max_rays=10**9,
        band_px=10**4,
        rng=np.random.default_rng(0),
    )
    print("pixels without a reading beside the head (any distance):", len(nr_all))
    for lab, ell in (("fit", e), ("best", best)):
        c, r, a = ell.center[None], ell.head2world[None], ell.semi_axes[None]
        vis = 1000 * math.sqrt(mean_squared_distance(up, c, r, a)[0])
        pen_s = seen.penetration(c, r, a)
        pen_n = FreeSpace(pc.viewpoint.copy(), nr_all).penetration(c, r, a)
        print(
            f"{lab}: visible RMSD {vis:.2f} mm; crosses {int((pen_s > 0).sum())} of {len(seen)} seen rays, "
            f"{int((pen_n > 0).sum())} no-return rays (max {1000 * pen_n.max():.1f} mm)"
        )
    loc_t = (upper_t - best.center) @ m2w[:3, :3]
    loc_c = (head - best.center) @ m2w[:3, :3]
    d = e.signed_distance(upper_t)
    for lo in (-0.10, -0.05, 0.0, 0.05):
        mt = (loc_t[:, 1] >= lo) & (loc_t[:, 1] < lo + 0.05)
        mc = (loc_c[:, 1] >= lo) & (loc_c[:, 1] < lo + 0.05) & (loc_c[:, 2] > 0)
        print(
            f"y in [{100 * lo:+.0f}, {100 * lo + 5:+.0f}) cm from the centre (face +): "
            f"cloud points {int(mc.sum())}, truth samples {int(mt.sum())}, "
            f"truth off the fit {1000 * d[mt].mean():+.1f} mm"
        )


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
