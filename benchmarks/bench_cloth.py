"""Cloth world rollouts (issue 6): median wall time of one rollout on one core, over constant-phi
paths that cover every outcome (early slips, successes, failures at the release), plus the
one-off cost of building the model and the start state. The CPU time of the process is reported
beside the wall time: on a machine shared with other jobs the wall time of one rollout is its CPU
time plus the time the core was given to others (the load average is reported too)."""

from __future__ import annotations

import os
import statistics
import time

PHIS = (0.2, 0.5, 0.7, 0.75, 0.8, 0.85, 0.9, 1.1, 1.3)
TARGET_S = 2.0


def run() -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import numpy as np

    from knitcap.policy.spline import Policy
    from knitcap.worlds.cloth.world import ClothWorld

    start = time.perf_counter()
    world = ClothWorld()
    _ = world.sim
    build_s = time.perf_counter() - start
    times, cpu, labels = [], [], []
    for phi in PHIS:
        t0, c0 = time.perf_counter(), time.process_time()
        outcome = world.rollout(Policy(np.full(6, phi)))
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        labels.append(outcome.label if not outcome.details["slip"] else "slip")
    median = statistics.median(times)
    return {
        "phis": list(PHIS),
        "outcomes": labels,
        "rollout_s": [round(t, 3) for t in times],
        "median_s": round(median, 3),
        "max_s": round(max(times), 3),
        "cpu_s": [round(t, 3) for t in cpu],
        "median_cpu_s": round(statistics.median(cpu), 3),
        "loadavg_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
        "build_and_preroll_s": round(build_s, 3),
        "timestep": world.params.timestep,
        "cap_vertices": int(world.sim.model.nflexvert),
        "target_s": TARGET_S,
        "target_met": median <= TARGET_S,
        "target_met_cpu": statistics.median(cpu) <= TARGET_S,
    }


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(), indent=2))
