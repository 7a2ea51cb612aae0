"""A digest of the head fit on fixed frames, to show that a change kept every bit of the fits.

    .venv/bin/python scripts/head_fit_digest.py            # one 12-hex digest a frame, and the CPU times
    .venv/bin/python scripts/head_fit_digest.py --fit '{"triaxial": false, "rim_incidence_deg": 90}'

The frames: the mannequin (with its table) at the benchmark's five placements (x -6..+6 cm, yaw
-16..+16 degrees, noise seeds 0-4) through each of kinect1, d435 and kinect2; each fitted with
``fit_head(cloud, seed=1, **FIT)`` after one warm-up fit (``--fit``: a JSON object of
``fit_head`` keyword arguments, default none). A frame's digest is the SHA-1 of the fitted
ellipsoid's centre, rotation and semi-axes as float64 bytes: equal digests, equal fits. Run it on
the version before a change and on the change (a worktree on ``PYTHONPATH`` for the first).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time

import numpy as np

from knitcap.head.cloud_io import cloud_from_points
from knitcap.head.mannequin import mannequin_mesh
from knitcap.head.pipeline import fit_head
from knitcap.head.scene import render_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fit", default="{}", help="fit_head keyword arguments as a JSON object")
    opts = json.loads(ap.parse_args().fit)
    mesh = mannequin_mesh(table=True)
    frames = []
    for sensor in ("kinect1", "d435", "kinect2"):
        for i in range(5):
            f = render_scene(
                mesh, head_position=(0.03 * i - 0.06, 0.0, 0.0), yaw_deg=8.0 * i - 16.0, seed=i, sensor=sensor
            ).frame
            frames.append(cloud_from_points(f.points, viewpoint=f.viewpoint))
    fit_head(frames[0], seed=1, **opts)  # warm-up: the first fit also imports pycma
    digests, cpu = [], []
    for pc in frames:
        c0 = time.process_time()
        e = fit_head(pc, seed=1, **opts).ellipsoid
        cpu.append(time.process_time() - c0)
        values = np.concatenate([np.ravel(e.center), np.ravel(e.head2world), [e.a, e.b, e.c]])
        digests.append(hashlib.sha1(values.astype(np.float64).tobytes()).hexdigest()[:12])
    print(" ".join(digests))
    print(f"cpu per fit: mean {np.mean(cpu):.3f} s, max {np.max(cpu):.3f} s")


if __name__ == "__main__":
    main()
