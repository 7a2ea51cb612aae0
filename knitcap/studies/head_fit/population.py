"""The labelled populations of the head-fit study: heads, placements and sensors, all seeded.

Two populations that share no seed: ``tuning`` (what the face model is fitted on and any setting is
chosen on) and ``report`` (what the results are reported on). Each is drawn from the named seed
stream ``(seed, STREAMS[population], kind, index)``.

Procedural heads (:class:`~.subjects.MannequinSpec`), uniform within ranges that cover adult heads:

* head breadth 2a in 135-165 mm and head length 2b in 175-215 mm: about the 1st to 99th
  percentiles of adult head breadth and length in the ANSUR II summary statistics (Gordon et al.,
  "2012 Anthropometric survey of U.S. Army personnel", NATICK/TR-15/007, 2014), with the cephalic
  index 2a / 2b kept in 0.68-0.90 (dolicho- to brachycephalic);
* the height of the vault above the centre, c, 90-110 mm (b = c is then rarely exact: the best
  spheroid is a compromise, as for real heads);
* nose protrusion 10-30 mm, the ridge sharp (width factor 0.6) to blunt (1.7); the lower face
  6-12 mm receding to 8 mm forward; a chin of 0-18 mm; a forehead sloping back by 0-15 mm;
* a quarter of them with 2-5 holes a frame.

Scan deformations (:class:`~.subjects.ScanSpec`): scale factors 0.92-1.08 on each axis, hair 0-15 mm
on the crown and the back (none on a third of them), a face smoothed toward an average by 0-100 %
(fully on a third of them, the "realistic head with a smoother face" that the template missed),
and 0-5 holes a frame.

Placements: yaw uniform in +-25 degrees (the targets' range; the paper placed within +-20) and the
head uniform in +-10 cm (x and y) on the table, and turned-away placements at 90-180 degrees either
way, which must be refused.

The camera: by default every placement is seen from the paper's set-up (§VII-A,
:func:`knitcap.head.camera.default_camera_pose`: 0.9 m from the table's centre, 45 degrees above
it). With ``camera_spread`` each placement also draws its own camera, the distance uniform in
:data:`CAMERA_DISTANCE_RANGE_M` and the elevation in :data:`CAMERA_ELEVATION_RANGE_DEG` (a tripod
beside a table, as a user sets one up), from a seed stream of its own (kind 4), so that the heads,
yaws, positions and noise seeds are those of the run without it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from knitcap.head.fit_defaults import PAPER_CAMERA_DISTANCE_M, PAPER_CAMERA_ELEVATION_DEG
from knitcap.studies.head_fit.subjects import MannequinSpec, ScanSpec

STREAMS = {"tuning": 11, "report": 23}
"""Seed-stream tags of the two populations (they share no draw)."""
SENSORS = ("kinect1", "kinect2", "d435")
YAW_RANGE_DEG = 25.0
POSITION_RANGE_M = 0.10
AWAY_RANGE_DEG = (90.0, 180.0)
#: The paper's camera (§VII-A): its distance (m) from the table's centre and elevation (degrees).
CAMERA_DISTANCE_M = PAPER_CAMERA_DISTANCE_M
CAMERA_ELEVATION_DEG = PAPER_CAMERA_ELEVATION_DEG
#: With ``camera_spread``: the ranges each placement's camera is drawn from. 0.7-1.3 m keeps the head
#: within every sensor model's working range (the D435's starts at 0.28 m, the Kinects' at 0.5 m)
#: and fills from about a third to a fifth of the image's height; 30-60 degrees above the head is
#: "diagonally above" (§VII-A) as a user's tripod puts it.
CAMERA_DISTANCE_RANGE_M = (0.7, 1.3)
CAMERA_ELEVATION_RANGE_DEG = (30.0, 60.0)


@dataclass(frozen=True)
class Placement:
    """One placement of a head: yaw (degrees), position on the table (m), noise seed, turned away,
    and the camera's distance (m) from the table's centre and elevation (degrees)."""

    index: int
    yaw_deg: float
    x: float
    y: float
    seed: int
    away: bool
    camera_distance_m: float = CAMERA_DISTANCE_M
    camera_elevation_deg: float = CAMERA_ELEVATION_DEG

    @property
    def default_camera(self) -> bool:
        """Seen from the paper's camera (the frames cached before the camera could vary)."""
        return (
            self.camera_distance_m == CAMERA_DISTANCE_M and self.camera_elevation_deg == CAMERA_ELEVATION_DEG
        )


def _rng(seed: int, population: str, kind: int, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), STREAMS[population], kind, index])


def mannequin_specs(count: int, seed: int, population: str) -> list[MannequinSpec]:
    """``count`` procedural heads of a population (see the module docstring)."""
    out = []
    for i in range(count):
        rng = _rng(seed, population, 1, i)
        while True:
            breadth, length = rng.uniform(0.135, 0.165), rng.uniform(0.175, 0.215)
            if 0.68 <= breadth / length <= 0.90:
                break
        out.append(
            MannequinSpec(
                name=f"{population[0]}m{i:02d}",
                a=breadth / 2,
                b=length / 2,
                c=float(rng.uniform(0.09, 0.11)),
                nose_protrusion=float(rng.uniform(0.010, 0.030)),
                nose_width=float(rng.uniform(0.6, 1.7)),
                face_depth=float(rng.uniform(-0.012, 0.008)),
                chin=float(rng.uniform(0.0, 0.018)),
                forehead_slope=float(rng.uniform(0.0, 0.015)),
                holes=int(rng.integers(2, 6)) if rng.uniform() < 0.25 else 0,
            )
        )
    return out


def scan_specs(count: int, seed: int, population: str) -> list[ScanSpec]:
    """``count`` deformations of the scan of a population (see the module docstring)."""
    out = []
    for i in range(count):
        rng = _rng(seed, population, 2, i)
        sx, sy, sz = (float(x) for x in rng.uniform(0.92, 1.08, 3))
        hair = 0.0 if i % 3 == 0 else float(rng.uniform(0.0, 0.015))
        smooth = 1.0 if i % 3 == 1 else float(rng.uniform(0.0, 1.0))
        out.append(ScanSpec(f"{population[0]}s{i:02d}", sx, sy, sz, hair, smooth, int(rng.integers(0, 6))))
    return out


def placements(
    spec_index: int, n_face: int, n_away: int, seed: int, population: str, camera_spread: bool = False
) -> list[Placement]:
    """The placements of one head: ``n_face`` within the targets' range, ``n_away`` turned away;
    with ``camera_spread`` each with its own camera (see the module docstring)."""
    rng = _rng(seed, population, 3, spec_index)
    cam_rng = _rng(seed, population, 4, spec_index)
    out = []
    for i in range(n_face + n_away):
        away = i >= n_face
        if away:
            yaw = float(rng.uniform(*AWAY_RANGE_DEG)) * (1.0 if rng.uniform() < 0.5 else -1.0)
        else:
            yaw = float(rng.uniform(-YAW_RANGE_DEG, YAW_RANGE_DEG))
        x, y = (float(v) for v in rng.uniform(-POSITION_RANGE_M, POSITION_RANGE_M, 2))
        pl = Placement(i, yaw, x, y, int(rng.integers(0, 2**31 - 1)), away)
        if camera_spread:
            pl = replace(
                pl,
                camera_distance_m=float(cam_rng.uniform(*CAMERA_DISTANCE_RANGE_M)),
                camera_elevation_deg=float(cam_rng.uniform(*CAMERA_ELEVATION_RANGE_DEG)),
            )
        out.append(pl)
    return out
