"""Head perception commands (paper §III, §VII-A): ``render-depth``, ``fit-head`` and
``study head-fit``. Heavy libraries are imported inside the commands."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from knitcap.cli.app import app, study_app
from knitcap.errors import KnitcapError


def _warn(message: str) -> None:
    print(f"knitcap: warning: {message}", file=sys.stderr)


@app.command("render-depth")
def render_depth_cmd(
    mesh: Path | None = typer.Argument(None, help="A head mesh (GLB, PLY, OBJ, STL...); or use --mannequin."),
    out: Path = typer.Option(..., "--out", help="The cloud to write (.ply, .pcd, .npy, .npz, .xyz)."),
    mannequin: bool = typer.Option(False, "--mannequin", help="Render the procedural mannequin head."),
    scale: float = typer.Option(1.0, "--scale", help="Scale factor of the mesh (to metres)."),
    mesh_up: str = typer.Option("z", "--mesh-up", help="The mesh's up axis: x, y, z, -x, ... or ux,uy,uz."),
    mesh_front: str = typer.Option("y", "--mesh-front", help="The direction the mesh's face looks along."),
    head_position: str = typer.Option(
        "0,0,0", "--head-position", help="Where the head centre goes, X,Y,Z m."
    ),
    yaw: float = typer.Option(0.0, "--yaw", help="Turn of the head about +z, degrees (0 faces the camera)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor noise."),
    table: bool = typer.Option(True, "--table/--no-table", help="Put the mannequin on its base on a table."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="Kinect noise and disparity quantisation."),
    distance: float = typer.Option(0.9, "--distance", help="Camera distance from the head position, m."),
    elevation: float = typer.Option(45.0, "--elevation", help="Camera's downward viewing angle, degrees."),
) -> None:
    """Render one 640 x 480 Kinect-v1-like depth frame of a head (paper §VII-A setup); writes the
    cloud in the world frame (+z up) and its ground truth in CLOUD.truth.json."""
    from knitcap.head.camera import default_camera_pose
    from knitcap.head.cloud_io import parse_vector
    from knitcap.head.scene import load_mesh, prepare_mesh, render_scene, write_scene

    if mannequin == (mesh is not None):
        raise KnitcapError("give either a MESH file or --mannequin (exactly one)")
    pos = parse_vector(head_position, 3, "--head-position")
    truth = None
    if mannequin:
        from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh

        m = prepare_mesh(mannequin_mesh(1.0, table=table), scale=scale, up=mesh_up, front=mesh_front,
                         anchor="origin")  # fmt: skip
        if mesh_up == "z" and mesh_front == "y":
            truth = mannequin_head_model(scale)
        source = f"mannequin(scale={scale})"
    else:
        assert mesh is not None
        m = prepare_mesh(load_mesh(mesh), scale=scale, up=mesh_up, front=mesh_front, anchor="top")
        source = str(mesh)
    cam = default_camera_pose(pos, distance=distance, elevation_deg=elevation)
    scene = render_scene(m, head_position=pos, yaw_deg=yaw, camera2world=cam, head_truth=truth, seed=seed,
                         noise=noise)  # fmt: skip
    n = int(scene.frame.valid.sum())
    if n == 0:
        raise KnitcapError("the camera sees nothing of the mesh (check --scale, --head-position, --mesh-up)")
    truth_file = write_scene(scene, out, mesh_source=source)
    vp = scene.frame.viewpoint
    print(f"wrote {out} ({n} valid points of 640 x 480; viewpoint {vp[0]:.3f},{vp[1]:.3f},{vp[2]:.3f} m)")
    print(f"wrote {truth_file} (ground-truth poses)")


@app.command("fit-head")
def fit_head_cmd(
    cloud: Path = typer.Argument(..., help="A depth cloud (.ply, .pcd, .npy, .npz, .xyz)."),
    out: Path = typer.Option(..., "--out", help="The knitcap.head/1 JSON file to write."),
    roi: str | None = typer.Option(
        None, "--roi", help="Region of interest xmin,xmax,ymin,ymax,zmin,zmax (m)."
    ),
    up: str = typer.Option("z", "--up", help="The cloud's up axis: x, y, z, -x, ... or ux,uy,uz."),
    viewpoint: str | None = typer.Option(
        None, "--viewpoint", help="Camera position X,Y,Z (default: the file's)."
    ),
    units: str = typer.Option("m", "--units", help="Units of the cloud: m or mm."),
    generations: int = typer.Option(30, "--generations", help="Active-CMA-ES generations."),
    popsize: int = typer.Option(8, "--popsize", help="Active-CMA-ES population (lambda)."),
    max_points: int = typer.Option(2000, "--max-points", help="Upper-head points CMA-ES evaluates."),
    seed: int = typer.Option(1, "--seed", help="Seed of CMA-ES and of the point subsample."),
    plot: Path | None = typer.Option(None, "--plot", help="Also write a Fig. 4-style figure (.png)."),
    history: Path | None = typer.Option(None, "--history", help="Also write the RMSD per generation (.csv)."),
    frame_id: str = typer.Option("world", "--frame-id", help="Name of the cloud's frame in the head file."),
) -> None:
    """Fit the head ellipsoid to one depth cloud (paper §III) and write the head file that
    ``knitcap trajectory --head`` reads."""
    import numpy as np

    from knitcap.head.cloud_io import load_cloud, parse_vector
    from knitcap.head.model import save_head
    from knitcap.head.pipeline import fit_head
    from knitcap.head.segment import parse_roi

    vp = parse_vector(viewpoint, 3, "--viewpoint") if viewpoint is not None else None
    box = parse_roi(roi) if roi is not None else None
    pc = load_cloud(cloud, units=units, up=up, viewpoint=vp)
    for w in pc.warnings:
        _warn(w)
    head = fit_head(pc, roi=box, generations=generations, popsize=popsize, max_points=max_points, seed=seed,
                    frame_id=frame_id)  # fmt: skip
    save_head(head, out)
    e = head.ellipsoid
    alpha, beta, gamma = (float(np.degrees(x)) for x in e.angles)
    fit = head.extra["fit"]
    print(f"wrote {out}")
    print(f"  centre      {e.center[0]:.4f} {e.center[1]:.4f} {e.center[2]:.4f} m")
    print(f"  semi-axes   a {e.a * 1000:.1f}  b {e.b * 1000:.1f}  c {e.c * 1000:.1f} mm")
    print(f"  angles      alpha {alpha:.1f}  beta {beta:.1f}  gamma {gamma:.1f} deg")
    print(f"  nose tip    {head.nose_tip[0]:.4f} {head.nose_tip[1]:.4f} {head.nose_tip[2]:.4f} m")
    print(
        f"  upper-head RMSD {head.extra['rmsd_upper_head'] * 1000:.2f} mm "
        f"over {fit['n_upper_head_points']} points "
        f"({fit['n_head_points']} head points; {fit['timings_s']['total']:.2f} s)"
    )
    if history is not None:
        from knitcap.fileio import write_bytes_atomic

        rows = ["generation,rmsd_m"] + [f"{i},{v:.9g}" for i, v in enumerate(head.extra["rmsd_history"])]
        write_bytes_atomic(("\n".join(rows) + "\n").encode(), history)
        print(f"wrote {history}")
    if plot is not None:
        from knitcap.head.plot import plot_head_fit

        plot_head_fit(head, pc.points @ pc.cloud2fit, plot)
        print(f"wrote {plot}")


@study_app.command("head-fit")
def study_head_fit_cmd(
    out: Path = typer.Option(
        Path("out/head-fit"), "--out", help="Folder for the table, CSV, JSON and figures."
    ),
    trials: int = typer.Option(10, "--trials", help="Placements per head (paper: 10)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the placements, the noise and CMA-ES."),
    generations: int = typer.Option(30, "--generations", help="Active-CMA-ES generations (paper: 30)."),
    scan: Path | None = typer.Option(
        None, "--scan", help="The real scan (default: ../shared/data/heads/...)."
    ),
    no_scan: bool = typer.Option(False, "--no-scan", help="Only the mannequin."),
    max_points: int = typer.Option(2000, "--max-points", help="Upper-head points CMA-ES evaluates."),
) -> None:
    """The head-fit experiment of paper §VII-A on the mannequin and the real scan: 10 placements within
    +-10 cm and +-20 degrees; RMSD per generation (Fig. 7) and against the mesh; SDs of alpha, a, b."""
    from knitcap.studies.head_fit import default_scan_path, run_head_fit_study

    scan_path = None if no_scan else (scan if scan is not None else default_scan_path())
    if scan is not None and not scan.exists():
        raise KnitcapError(f"scan not found: {scan}")
    if scan_path is not None and not Path(scan_path).exists():
        _warn(f"the real scan is not at {scan_path}; the study runs on the mannequin only")
        scan_path = None
    result = run_head_fit_study(out, trials=trials, seed=seed, generations=generations, scan_path=scan_path,
                                max_points=max_points, progress=True)  # fmt: skip
    print(result.markdown_table())
    for f in result.files:
        print(f"wrote {f}")
