"""The head fit's default budget: how long Active-CMA-ES refines and on how many points; and the
paper's camera, the default of the rendered frames and the studies.

Kept free of NumPy so that the command line can show the defaults without importing the fit.
"""

from __future__ import annotations

__all__ = [
    "GENERATIONS",
    "MAX_GENERATIONS",
    "MAX_POINTS",
    "PAPER_CAMERA_DISTANCE_M",
    "PAPER_CAMERA_ELEVATION_DEG",
    "STEP_TOL",
]

#: Default generations (of lambda = 8). The paper's 30 sufficed for its four variables; with b = c
#: free and the outline's term the landscape is a long valley (b against C_v and C_w) that 30
#: generations do not finish. Found, on the version of the time (docs/head-model.md, (e)), on the
#: reported population's eight worst fits (ratio 2.3-3.6): their best objective's root still fell by
#: 0.15-2.0 mm between generations 30 and 60 and by at most 0.003 mm between 60 and 200 (those eight;
#: a run stalled at generation 60 gains more, see MAX_GENERATIONS). Chosen on the tuning population
#: (20 procedural + 10 scan heads x 4 placements x 3 sensors, docs/head-model.md): 60 generations cut
#: its worst ratio 1.99 / 2.37 / 2.37 -> 1.67 / 1.98 / 2.13 (kinect1 / kinect2 / d435) and its p90
#: 1.44 / 1.43 / 1.60 -> 1.35 / 1.37 / 1.50; 90 changed no median or p90 by more than 0.005.
GENERATIONS = 60
#: After :data:`GENERATIONS`, CMA-ES goes on until every one of its standard deviations is below
#: STEP_TOL of its variable's scale (:data:`knitcap.head.refine.PARAM_SCALE`: 0.2 mm for the lengths,
#: 1 mrad for gamma'), or MAX_GENERATIONS have run. Why: a run that had not converged by generation
#: 60 made the worst fits, and they were chaotic, a bit's difference elsewhere moving a frame's ratio
#: by 0.1-0.4. On the report population's worst fit (rm04, D435, seed 0, placement 9; ratio 3.38)
#: CMA-ES's best stood from generation 5 while its mean wandered; it converged at generation 143,
#: ratio 1.12. On the tuning population (`scripts/head_fit_tuning.py`, 356 fits at the paper's camera
#: and 351 with the camera spread), against 60 generations: the ratio's paired mean change -0.006 /
#: -0.005 / -0.009 and -0.007 / -0.005 / -0.003 (kinect1 / kinect2 / d435; median 0: a quarter to
#: a third of the runs had converged by 60 and are unchanged), fits moved by more than 0.1: 9 down
#: and 2 up, 10 and 5; every fit within 0.09 and 0.14 of a fixed 200 generations. The generations
#: run: median 71-72, 90th percentile 99-101, largest 137-154, none at the cap. A fixed 120 gained as
#: much at 1.0-1.4 times the wall time; racing two or three CMA-ES runs to generation 15-20 and
#: going on with the better was mixed (as many fits moved up as down at the paper's camera).
#: docs/results/head-fit-population.md, "This version: CMA-ES until converged", has the tables.
MAX_GENERATIONS = 200
#: The step tolerance of that convergence, as a fraction of each variable's scale (see above).
STEP_TOL = 0.02
#: Default number of upper-head points CMA-ES evaluates (a seeded subsample): 1,000 fit as well as
#: 2,000 on the tuning population (median ratios within 0.01) at half the cost of a generation.
MAX_POINTS = 1000
#: The paper's camera (§VII-A): its distance (m) from the head and its downward viewing angle
#: (degrees): the defaults of :func:`knitcap.head.camera.default_camera_pose`, ``render-depth`` and
#: the head-fit studies.
PAPER_CAMERA_DISTANCE_M = 0.9
PAPER_CAMERA_ELEVATION_DEG = 45.0
