"""Benchmark: one 640 x 480 frame of the mannequin to a fitted head (paper §III), new cues included.

Target (issue 14, item 7): the whole fit (segmentation, the face by evidence, tilt, initialisation,
refinement) within 0.5 s per 640 x 480 frame on one core. The fit is single-threaded; it is timed
in-process after one warm-up fit (the first fit of a process also pays for importing pycma), as
this process's CPU time (the target; wall time on a shared machine includes waiting for a core),
over ``repeats`` frames of each 640 x 480 sensor (kinect1, d435) with different noise seeds and
placements; the render is not timed. Also records the accuracy cost of subsampling the upper-head
points that CMA-ES evaluates.

Run: ``python benchmarks/bench_head_fit.py [--out FILE.json]``; ``run() -> dict`` for benchmarks/run.py.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import time
from pathlib import Path


def run(repeats: int = 5, subsample_sizes: tuple[int, ...] = (500, 1000, 2000, 100000)) -> dict:
    """Time the pipeline and measure the RMSD against the subsample size; returns a JSON-able dict."""
    import numpy as np

    t0 = time.perf_counter()
    importlib.import_module("cma")  # timed: the cold-start cost of the first fit
    import_cma_s = time.perf_counter() - t0
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS, MAX_POINTS
    from knitcap.head.mannequin import mannequin_mesh
    from knitcap.head.pipeline import fit_head
    from knitcap.head.scene import render_scene

    mesh = mannequin_mesh(table=True)
    frames = []
    t0 = time.perf_counter()
    for sensor in ("kinect1", "d435"):
        for i in range(repeats):
            f = render_scene(
                mesh, head_position=(0.03 * i - 0.06, 0.0, 0.0), yaw_deg=8.0 * i - 16.0, seed=i, sensor=sensor
            ).frame
            assert f.depth.shape == (480, 640)
            frames.append(cloud_from_points(f.points, viewpoint=f.viewpoint))
    render_s = (time.perf_counter() - t0) / len(frames)
    fit_head(frames[0], seed=1)  # warm-up
    wall, cpu, steps, gens = [], [], [], []
    for pc in frames:
        w0, c0 = time.perf_counter(), time.process_time()
        head = fit_head(pc, seed=1)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
        steps.append(head.extra["fit"]["timings_s"])
        gens.append(int(head.extra["fit"]["generations_run"]))
    per_step = {k: statistics.mean(s[k] for s in steps) for k in steps[0]}
    sub = {}
    for n in subsample_sizes:
        rmsd, secs = [], []
        for pc in frames[:repeats]:
            w0 = time.perf_counter()
            h = fit_head(pc, seed=1, max_points=n)
            secs.append(time.perf_counter() - w0)
            rmsd.append(1000 * h.extra["rmsd_upper_head"])
        sub[str(n)] = {"rmsd_mm_mean": float(np.mean(rmsd)), "fit_s_mean": float(np.mean(secs))}
    return {
        "benchmark": "head_fit",
        "what": "one 640x480 mannequin frame (kinect1 and d435, 0.9 m, 45 deg) to a fitted head: "
        "segmentation, face by evidence, tilt, initialisation, refinement with the defaults "
        f"({GENERATIONS} generations of lambda 8, then on until converged up to {MAX_GENERATIONS}, on at "
        f"most {MAX_POINTS} points)",
        "repeats": repeats,
        "frames": len(frames),
        "fit_wall_s": {"mean": statistics.mean(wall), "max": max(wall), "min": min(wall)},
        "fit_cpu_s": {"mean": statistics.mean(cpu), "max": max(cpu)},
        "steps_wall_s": per_step,
        "generations_run": {"mean": statistics.mean(gens), "max": max(gens), "min": min(gens)},
        "target_s": 0.5,
        # on a shared machine wall time includes waiting for the core; CPU time is the fit's own cost
        "meets_target_cpu": max(cpu) <= 0.5,
        "meets_target_wall": max(wall) <= 0.5,
        "target_met": max(cpu) <= 0.5,
        "load_average": list(os.getloadavg()),
        "render_s": render_s,
        "import_cma_s": import_cma_s,
        "subsample": sub,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="write the result as JSON here")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    result = run(repeats=args.repeats)
    text = json.dumps(result, indent=2)
    if args.out is not None:
        from knitcap.fileio import write_bytes_atomic

        write_bytes_atomic((text + "\n").encode(), args.out)
    print(text)


if __name__ == "__main__":
    main()
