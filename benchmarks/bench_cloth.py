"""Cloth world rollouts (issue 15, item 6): the median CPU time of one rollout on one core, before
and after the speed-up, over constant-phi paths that cover every outcome (early slips, successes,
failures at the release), in the deterministic world (the same rollouts in both), plus rollouts
under the robot's variability and the one-off cost of building a model and its start state.

"before" is the world of issue 6 (5 ms steps, 30 CG iterations); "after" the defaults (7 ms, 15).
CPU time (``time.process_time``) is the measure: on a machine shared with other jobs the wall
time of a rollout is its CPU time plus the time the core was given to others (the load average is
reported too). The target: the median "after" rollout at most 0.5 s of CPU.

    OMP_NUM_THREADS=1 taskset -c 0 .venv/bin/python benchmarks/bench_cloth.py
"""

from __future__ import annotations

import os
import statistics
import time

PHIS = (0.2, 0.5, 0.7, 0.75, 0.8, 0.85, 0.9, 1.1, 1.3)
BEFORE = {"timestep": 0.005, "solver_iterations": 30}
TARGET_CPU_S = 0.5
VARIED_SEEDS = (1, 2, 3, 4, 5)


def _time(world, phis, seeds=None) -> dict:
    import numpy as np

    from knitcap.policy.spline import Policy

    cpu, wall, labels = [], [], []
    for i, phi in enumerate(phis):
        seed = None if seeds is None else seeds[i % len(seeds)]
        t0, c0 = time.perf_counter(), time.process_time()
        o = world.rollout(Policy(np.full(6, phi)), seed=seed)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        labels.append(o.label if not o.details["slip"] else "slip")
    return {
        "outcomes": labels,
        "cpu_s": [round(t, 3) for t in cpu],
        "median_cpu_s": round(statistics.median(cpu), 3),
        "median_wall_s": round(statistics.median(wall), 3),
    }


def run() -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from knitcap.worlds.cloth.world import ClothWorld

    out: dict = {
        "phis": list(PHIS),
        "loadavg_1min_start": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }
    for name, params in (("before", BEFORE), ("after", {})):
        world = ClothWorld.from_params(workers=0, variability="none", **params)
        c0 = time.process_time()
        _ = world.sim
        res = _time(world, PHIS)
        res["build_and_preroll_cpu_s"] = round(time.process_time() - c0 - sum(res["cpu_s"]), 3)
        res["timestep"] = world.params.timestep
        res["solver_iterations"] = world.params.solver_iterations
        out[name] = res
    varied = ClothWorld.from_params(workers=0)
    _ = varied.sim
    out["after_with_variability"] = _time(varied, PHIS, VARIED_SEEDS)
    out["speedup"] = round(out["before"]["median_cpu_s"] / out["after"]["median_cpu_s"], 3)
    out["same_outcomes"] = out["before"]["outcomes"] == out["after"]["outcomes"]
    out["loadavg_1min_end"] = round(os.getloadavg()[0], 2)
    out["target_cpu_s"] = TARGET_CPU_S
    out["target_met"] = out["after"]["median_cpu_s"] <= TARGET_CPU_S
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(), indent=2))
