"""The ellipsoid-fitting experiment of paper §VII-A, on the mannequin and on a real scan.

"We randomly placed the head on the tabletop at ten slightly different positions and horizontal
orientations (within a range of about +-10 cm and +-20 degrees ...). The standard deviation of alpha
was 0.95 degrees. The repeatability of the estimation of a (SD = 0.64 mm) was better than that of
the other scale parameter b = c which had a standard deviation of 2.3 mm. [The RMSD of the visible
upper head points] has converged to a value of 2.61 mm (SD = 0.27 mm). ... we measured the distances
of the upper head vertices [of a laser-scanned mesh] from the ellipsoid model. The RMSD averaged
over the ten trials was 3.6 mm (SD = 0.75 mm)."

Here each head (the procedural mannequin, and the LeePerrySmith scan when available) is placed
``trials`` times with a yaw uniform in +-20 degrees and a position uniform in +-10 cm (x and y) on the
table, rendered by the virtual Kinect (default pose: 0.9 m away, 45 degrees down) with its noise,
and fitted by :func:`knitcap.head.pipeline.fit_head`. Measured per trial:

* the RMSD of the visible upper-head points from the fitted ellipsoid (the objective's points, all
  of them), and its history per generation (Fig. 7);
* the RMSD of the ground-truth mesh's upper head from the fitted ellipsoid (we know the placement,
  so no ICP is needed). The paper measured vertices of a laser scan; the scan here has a far denser
  face than skull and separate eyeball parts inside the sockets, so we use 20,000 points sampled
  uniformly by area (seeded) on the head's outer surface (the mesh's largest connected part), and of
  those the ones above the height nose_z + (top_z - nose_z) / 4, the ellipsoid centre's height by
  eq. (1) with b = c = 3/4 (top - nose) (for the mannequin: z = 0, its ellipsoid's uv-plane);
* beside it, the RMSD of the best oblate spheroid (b = c, all 8 parameters free, least squares on
  the same vertices): the model's own limit for that mesh;
* alpha, a, b = c (their SD across trials), the nose-tip error and the symmetry-plane error (the
  angle between the normals, and the distance of the true nose tip from the fitted plane).
"""

from __future__ import annotations

import csv
import importlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic, write_json_atomic
from knitcap.geometry.ellipsoid import Ellipsoid
from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS, MAX_POINTS

FloatArray = NDArray[np.float64]

#: The paper's numbers (§VII-A).
PAPER = {
    "rmsd_visible_mm": (2.61, 0.27),
    "rmsd_mesh_mm": (3.6, 0.75),
    "sd_alpha_deg": 0.95,
    "sd_a_mm": 0.64,
    "sd_b_mm": 2.3,
}
#: LeePerrySmith.glb: about 47 mm per unit, +Y up, face toward +Z (shared/data/heads/README.md).
SCAN_SCALE = 0.047
SCAN_UP = "y"
SCAN_FRONT = "z"


def default_scan_path() -> Path:
    """The real scan beside the project: ``../shared/data/heads/LeePerrySmith.glb``."""
    return Path(__file__).resolve().parents[3].parent / "shared" / "data" / "heads" / "LeePerrySmith.glb"


@dataclass
class HeadSubject:
    """A head to place: its mesh prepared to the mannequin convention, the ground-truth upper-head
    vertices (mesh frame), the true nose tip and symmetry plane, and where known its ellipsoid."""

    name: str
    mesh: Any
    upper_vertices: FloatArray
    nose_tip: FloatArray
    plane_point: FloatArray
    plane_normal: FloatArray
    truth: Ellipsoid | None = None
    best_spheroid: Ellipsoid | None = None
    best_spheroid_rmsd: float = float("nan")


def upper_head_vertices(vertices: FloatArray, nose_tip: FloatArray) -> FloatArray:
    """Points above nose_z + (top_z - nose_z) / 4 (see the module docstring)."""
    top = float(vertices[:, 2].max())
    cut = float(nose_tip[2]) + (top - float(nose_tip[2])) / 4.0
    return vertices[vertices[:, 2] > cut]


def surface_samples(mesh: Any, count: int = 20000, seed: int = 0) -> FloatArray:
    """``count`` points uniform by area on the largest connected part of ``mesh`` (seeded)."""
    import trimesh

    parts = mesh.split(only_watertight=False)
    main = max(parts, key=lambda m: m.area) if len(parts) else mesh
    pts, _ = trimesh.sample.sample_surface(main, count, seed=seed)
    return np.asarray(pts, float)


def fit_best_spheroid(vertices: FloatArray, start: Ellipsoid) -> tuple[Ellipsoid, float]:
    """The oblate spheroid (b = c; centre, three angles, a, b free) nearest the vertices in the
    least-squares sense (Eberly distances, scipy's trust-region least squares), from ``start``."""
    from scipy.optimize import least_squares

    from knitcap.geometry.distance import ellipsoid_signed_distance
    from knitcap.geometry.ellipsoid import rotation_from_angles

    al, be, ga = start.angles
    x0 = np.concatenate([start.center, [al, be, ga, start.a, 0.5 * (start.b + start.c)]])

    def resid(x: FloatArray) -> FloatArray:
        rot = rotation_from_angles(x[3], x[4], x[5])
        local = (vertices - x[:3]) @ rot
        return ellipsoid_signed_distance(local, [abs(x[6]), abs(x[7]), abs(x[7])])[0]

    sol = least_squares(resid, x0, x_scale=[0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.01, 0.01], method="trf")
    x = sol.x
    ell = Ellipsoid.from_angles(x[:3], x[3], x[4], x[5], [abs(x[6]), abs(x[7]), abs(x[7])])
    return ell, float(np.sqrt(np.mean(sol.fun**2)))


def mannequin_subject() -> HeadSubject:
    """The procedural mannequin on its base on the table, with its exact ground truth."""
    from knitcap.head.mannequin import NOSE_TIP, mannequin_head_model, mannequin_mesh, mannequin_parts

    truth = mannequin_head_model().ellipsoid
    nose = np.asarray(NOSE_TIP, float)
    upper = upper_head_vertices(surface_samples(mannequin_parts(base=False)["head"]), nose)
    best, rmsd = fit_best_spheroid(upper, truth)
    return HeadSubject(
        name="mannequin", mesh=mannequin_mesh(table=True), upper_vertices=upper, nose_tip=nose,
        plane_point=np.zeros(3), plane_normal=np.array([1.0, 0.0, 0.0]), truth=truth, best_spheroid=best,
        best_spheroid_rmsd=rmsd,
    )  # fmt: skip


def scan_subject(path: str | os.PathLike[str]) -> HeadSubject:
    """The LeePerrySmith scan (head and shoulders), in metres, face toward +y, on a table. Its
    symmetry plane is taken as the scan's x = 0 plane (the scan is close to mirror symmetric); the
    nose tip is its frontmost vertex above the chin."""
    import trimesh

    from knitcap.head.scene import load_mesh, orientation_matrix, prepare_mesh

    raw = load_mesh(path)
    mesh = prepare_mesh(raw, scale=SCAN_SCALE, up=SCAN_UP, front=SCAN_FRONT, anchor="top")
    rot = orientation_matrix(SCAN_UP, SCAN_FRONT)
    shift = np.asarray(mesh.vertices[0]) - rot @ (SCAN_SCALE * np.asarray(raw.vertices[0]))
    v = np.asarray(mesh.vertices)
    top = v[:, 2].max()
    head_region = v[:, 2] > top - 0.2
    nose = v[np.flatnonzero(head_region)[np.argmax(v[head_region, 1])]].copy()
    samples = surface_samples(mesh)
    upper = upper_head_vertices(samples[samples[:, 2] > top - 0.2], nose)
    best, rmsd = fit_best_spheroid(
        upper, Ellipsoid.from_angles([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, [0.075, 0.1, 0.1])
    )
    # a table under the bust, as in the paper's setup
    bottom = v[:, 2].min()
    table = trimesh.creation.box(extents=(1.0, 1.0, 0.03))
    table.apply_translation([0.0, 0.2, bottom - 0.015 + 0.002])
    scene_mesh = trimesh.util.concatenate([mesh, table])
    return HeadSubject(
        name="scan", mesh=scene_mesh, upper_vertices=upper, nose_tip=nose, plane_point=shift.copy(),
        plane_normal=rot @ np.array([1.0, 0.0, 0.0]), truth=None, best_spheroid=best, best_spheroid_rmsd=rmsd,
    )  # fmt: skip


@dataclass
class HeadFitTrial:
    """One placement and its fit; lengths in mm, angles in degrees, time in s."""

    head: str
    trial: int
    yaw_deg: float
    x: float
    y: float
    rmsd_visible_mm: float
    rmsd_mesh_mm: float
    alpha_deg: float
    gamma_error_deg: float
    a_mm: float
    b_mm: float
    nose_error_mm: float
    plane_angle_deg: float
    plane_offset_mm: float
    n_upper_points: int
    fit_time_s: float
    fit_cpu_s: float
    history_mm: list[float] = field(default_factory=list)
    generations_run: int = 0
    converged: bool | None = None


def run_trial(subject: HeadSubject, trial: int, yaw_deg: float, xy: tuple[float, float], *, seed: int,
              generations: int = GENERATIONS, max_generations: int | None = MAX_GENERATIONS,
              max_points: int = MAX_POINTS) -> tuple[HeadFitTrial, Any, Any]:  # fmt: skip
    """Render one placement of ``subject`` and fit it; returns the trial, the head and the frame."""
    from knitcap.head.cloud_io import cloud_from_points
    from knitcap.head.pipeline import fit_head
    from knitcap.head.scene import render_scene

    scene = render_scene(subject.mesh, head_position=(xy[0], xy[1], 0.0), yaw_deg=yaw_deg, seed=seed)
    f = scene.frame
    r, c = f.mesh2world[:3, :3], f.mesh2world[:3, 3]
    pc = cloud_from_points(f.points, viewpoint=f.viewpoint, source=f"{subject.name}#{trial}")
    # CPU time of the fit's own thread (it is single-threaded): the process's would also count the
    # renderer's worker threads, which spin on for a while after the cast (about 0.1 s a frame)
    t0, c0 = time.perf_counter(), time.thread_time()
    head = fit_head(pc, generations=generations, max_generations=max_generations, max_points=max_points,
                    seed=seed + 1)  # fmt: skip
    dt, dc = time.perf_counter() - t0, time.thread_time() - c0
    e = head.ellipsoid
    mesh_upper = subject.upper_vertices @ r.T + c
    rmsd_mesh = float(np.sqrt(np.mean(e.signed_distance(mesh_upper) ** 2)))
    nose_true = r @ subject.nose_tip + c
    n_true = r @ subject.plane_normal
    n_fit = head.symmetry_plane[1]
    plane_angle = math.degrees(math.acos(min(1.0, abs(float(n_true @ n_fit)))))
    plane_offset = abs(float((nose_true - head.symmetry_plane[0]) @ n_fit))
    alpha, _beta, gamma = e.angles
    gamma_true = math.radians(yaw_deg)
    dg = (gamma - gamma_true + math.pi) % (2 * math.pi) - math.pi
    res = HeadFitTrial(
        head=subject.name, trial=trial, yaw_deg=yaw_deg, x=xy[0], y=xy[1],
        rmsd_visible_mm=1000 * head.extra["rmsd_upper_head"], rmsd_mesh_mm=1000 * rmsd_mesh,
        alpha_deg=math.degrees(alpha), gamma_error_deg=math.degrees(dg), a_mm=1000 * e.a, b_mm=1000 * e.b,
        nose_error_mm=1000 * float(np.linalg.norm(head.nose_tip - nose_true)), plane_angle_deg=plane_angle,
        plane_offset_mm=1000 * plane_offset, n_upper_points=int(head.extra["fit"]["n_upper_head_points"]),
        fit_time_s=dt,
        fit_cpu_s=dc, history_mm=[1000 * x for x in head.extra["rmsd_history"]],
        generations_run=int(head.extra["fit"]["generations_run"]),
        converged=head.extra["fit"]["converged"],
    )  # fmt: skip
    return res, head, f


def summarise(trials: list[HeadFitTrial], subject: HeadSubject) -> dict[str, Any]:
    """Means and SDs (ddof = 1) of one head's trials, beside the ground truth where known."""

    def ms(name: str) -> tuple[float, float]:
        x = np.array([getattr(t, name) for t in trials], float)
        return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0

    out: dict[str, Any] = {"head": subject.name, "trials": len(trials)}
    for k in ("rmsd_visible_mm", "rmsd_mesh_mm", "alpha_deg", "gamma_error_deg", "a_mm", "b_mm",
              "nose_error_mm", "plane_angle_deg", "plane_offset_mm", "fit_time_s", "fit_cpu_s"):  # fmt: skip
        out[k] = ms(k)
    out["best_spheroid_rmsd_mm"] = 1000 * subject.best_spheroid_rmsd
    if subject.best_spheroid is not None:
        out["best_spheroid_axes_mm"] = (1000 * subject.best_spheroid.semi_axes).tolist()
    if subject.truth is not None:
        out["truth_axes_mm"] = (1000 * subject.truth.semi_axes).tolist()
    out["nose_error_max_mm"] = float(max(t.nose_error_mm for t in trials))
    out["plane_angle_max_deg"] = float(max(t.plane_angle_deg for t in trials))
    return out


@dataclass
class HeadFitStudy:
    """The study's trials, summaries (one per head) and the files written."""

    trials: list[HeadFitTrial]
    summaries: list[dict[str, Any]]
    files: list[Path]
    settings: dict[str, Any]

    def markdown_table(self) -> str:
        """The study's table (Markdown), with the paper's values."""
        heads = [s["head"] for s in self.summaries]
        rows = [
            ("RMSD of visible upper-head points, mm", "rmsd_visible_mm", "2.61 (SD 0.27)", "msd"),
            ("RMSD of the mesh upper head (area samples), mm", "rmsd_mesh_mm", "3.6 (SD 0.75)", "msd"),
            ("  best oblate spheroid for the mesh, mm", "best_spheroid_rmsd_mm", "", "val"),
            ("SD of alpha, deg", "alpha_deg", "0.95", "sd"),
            ("SD of a, mm", "a_mm", "0.64", "sd"),
            ("SD of b = c, mm", "b_mm", "2.3", "sd"),
            ("alpha, deg", "alpha_deg", "", "msd"),
            ("a, mm", "a_mm", "", "msd"),
            ("b = c, mm", "b_mm", "", "msd"),
            ("  best spheroid (a, b = c), mm", "best_spheroid_axes_mm", "", "axes"),
            ("gamma error, deg", "gamma_error_deg", "", "msd"),
            ("nose-tip error, mm (max)", "nose_error_mm", "", "msdmax"),
            ("symmetry-plane angle error, deg (max)", "plane_angle_deg", "", "msdmaxp"),
            ("true nose tip to fitted plane, mm", "plane_offset_mm", "", "msd"),
            ("fit time per frame (wall, shared machine), s", "fit_time_s", "", "msd"),
            ("fit CPU time per frame (one core), s", "fit_cpu_s", "", "msd"),
        ]
        lines = ["| quantity | " + " | ".join(heads) + " | paper |", "|---|" + "---|" * len(heads) + "---|"]
        for label, key, paper, kind in rows:
            cells = []
            for s in self.summaries:
                v = s.get(key)
                if v is None:
                    cells.append("")
                elif kind == "msd":
                    cells.append(f"{v[0]:.2f} (SD {v[1]:.2f})")
                elif kind == "sd":
                    cells.append(f"{v[1]:.2f}")
                elif kind == "val":
                    cells.append(f"{v:.2f}")
                elif kind == "axes":
                    cells.append(f"{v[0]:.1f}, {v[1]:.1f}")
                elif kind == "msdmax":
                    cells.append(f"{v[0]:.2f} (SD {v[1]:.2f}; max {s['nose_error_max_mm']:.2f})")
                else:
                    cells.append(f"{v[0]:.2f} (SD {v[1]:.2f}; max {s['plane_angle_max_deg']:.2f})")
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
        return "\n".join(lines)


def _placements(trials: int, rng: np.random.Generator) -> list[tuple[float, tuple[float, float]]]:
    return [(float(rng.uniform(-20, 20)), (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1))))
            for _ in range(trials)]  # fmt: skip


def run_head_fit_study(
    out_dir: str | os.PathLike[str],
    *,
    trials: int = 10,
    seed: int = 0,
    generations: int = GENERATIONS,
    max_generations: int | None = MAX_GENERATIONS,
    scan_path: str | os.PathLike[str] | None = None,
    max_points: int = MAX_POINTS,
    progress: bool = False,
) -> HeadFitStudy:
    """Run the §VII-A experiment; write ``head-fit-trials.csv``, ``head-fit-summary.json``,
    ``head-fit.md``, Fig. 7 (``fig7-rmsd-per-generation.png``) and a Fig. 2 and a Fig. 4 per head (its
    trial 0) to ``out_dir``."""
    from knitcap.head.plot import plot_head_fit, plot_rmsd_history, plot_symmetry
    from knitcap.head.segment import segment_head

    if trials < 2:
        raise KnitcapError("the study needs at least 2 trials (it reports standard deviations)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    subjects = [mannequin_subject()]
    if scan_path is not None:
        subjects.append(scan_subject(scan_path))
    importlib.import_module("cma")  # so that no trial's time includes importing pycma
    rng = np.random.default_rng(seed)
    placements = _placements(trials, rng)
    all_trials: list[HeadFitTrial] = []
    summaries = []
    files: list[Path] = []
    total = trials * len(subjects)
    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("head-fit trials", total=total)
    try:
        for si, subject in enumerate(subjects):
            mine = []
            for i, (yaw, xy) in enumerate(placements):
                tr, head, frame = run_trial(subject, i, yaw, xy, seed=seed * 1000 + 100 * si + i,
                                            generations=generations, max_generations=max_generations,
                                            max_points=max_points)  # fmt: skip
                mine.append(tr)
                if i == 0:
                    fig = out / f"fig4-{subject.name}.png"
                    plot_head_fit(head, frame.valid_points(), fig, title=f"{subject.name}, trial 0")
                    pts = frame.valid_points()
                    fig2 = out / f"fig2-{subject.name}.png"
                    plot_symmetry(pts[segment_head(pts, frame.viewpoint).head_index], frame.viewpoint, fig2)
                    files += [fig, fig2]
                if bar is not None:
                    bar.advance(task)
            all_trials += mine
            summaries.append(summarise(mine, subject))
    finally:
        if bar is not None:
            bar.stop()
    settings = {"trials": trials, "seed": seed, "generations": generations,
                "max_generations": max_generations, "max_points": max_points,
                "yaw_range_deg": 20, "position_range_m": 0.1, "camera": "0.9 m, 45 deg down",
                "scan": None if scan_path is None else str(scan_path)}  # fmt: skip
    study = HeadFitStudy(all_trials, summaries, files, settings)
    # files
    buf = io.StringIO()
    names = [k for k in asdict(all_trials[0]) if k != "history_mm"]
    w = csv.writer(buf)
    w.writerow(names)
    for t in all_trials:
        d = asdict(t)
        w.writerow([d[k] for k in names])
    csv_path = out / "head-fit-trials.csv"
    write_bytes_atomic(buf.getvalue().encode(), csv_path)
    # a run that converged before the longest stopped there: its best so far is that of its last
    # generation from then on
    longest = max(len(t.history_mm) for t in all_trials)

    def padded(h: list[float]) -> list[float]:
        return h + [h[-1]] * (longest - len(h))

    hist = np.array([[padded(t.history_mm) for t in all_trials if t.head == s.name] for s in subjects])
    hist_path = out / "head-fit-rmsd-per-generation.csv"
    hb = io.StringIO()
    hw = csv.writer(hb)
    hw.writerow(["generation"] + [f"{s.name}_{k}" for s in subjects for k in ("mean_mm", "sd_mm")])
    for g in range(hist.shape[2]):
        row: list[Any] = [g]
        for si in range(len(subjects)):
            row += [f"{hist[si, :, g].mean():.4f}", f"{hist[si, :, g].std(ddof=1):.4f}"]
        hw.writerow(row)
    write_bytes_atomic(hb.getvalue().encode(), hist_path)
    json_path = out / "head-fit-summary.json"
    write_json_atomic({"schema": "knitcap.study.head-fit/1", "settings": settings, "paper": PAPER,
                       "summaries": summaries}, json_path)  # fmt: skip
    fig7 = out / "fig7-rmsd-per-generation.png"
    plot_rmsd_history(hist / 1000.0, fig7, labels=[s.name for s in subjects])
    md_path = out / "head-fit.md"
    write_bytes_atomic((study.markdown_table() + "\n").encode(), md_path)
    files += [csv_path, hist_path, json_path, fig7, md_path]
    json.dumps(summaries)  # a summary must stay JSON-serialisable
    return study
