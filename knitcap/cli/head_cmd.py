"""Head perception commands (paper §III): ``render-depth`` and ``fit-head``. Every number is
checked at the edge (:mod:`knitcap.checks`); heavy libraries are imported inside the commands."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from knitcap.cli.app import app
from knitcap.cli.head_options import (
    check_budget,
    generations_option,
    max_generations_option,
    no_triaxial_option,
    outline_weight_option,
    rim_incidence_option,
)
from knitcap.errors import KnitcapError
from knitcap.fileio import Format
from knitcap.head.fit_defaults import MAX_POINTS as MAX_POINTS_DEFAULT
from knitcap.head.fit_defaults import PAPER_CAMERA_DISTANCE_M, PAPER_CAMERA_ELEVATION_DEG

#: Upper bounds of the size options (no typo passes them).
MAX_POPSIZE = 1000
MAX_POINTS = 1_000_000
MAX_RENDER_FRAMES = 300
MAX_COORDINATE = 100.0  # metres, for positions given on the command line

#: What ``render-depth --out`` writes (write_scene): clouds, a depth image, ROS bags.
SCENE_FORMATS = tuple(
    Format(name, (suffix,), binary=True)
    for name, suffix in (
        ("ply", ".ply"),
        ("pcd", ".pcd"),
        ("npy", ".npy"),
        ("npz", ".npz"),
        ("xyz", ".xyz"),
        ("png", ".png"),
        ("bag", ".bag"),
        ("db3", ".db3"),
        ("mcap", ".mcap"),
    )
)


def _warn(message: str) -> None:
    print(f"knitcap: warning: {message}", file=sys.stderr)


def _vector(text: str, name: str, *, nonzero: bool = False, bound: float = MAX_COORDINATE, unit: str = "m"):
    from knitcap.head.cloud_io import parse_vector

    v = parse_vector(text, 3, name)
    if abs(v).max() > bound:
        raise KnitcapError(f"{name} must have coordinates within +-{bound:g} {unit}, got {text!r}")
    if nonzero and not abs(v).max() > 0:
        raise KnitcapError(f"{name} must be a non-zero direction, got {text!r}")
    return v


@app.command("render-depth")
def render_depth_cmd(
    mesh: Path | None = typer.Argument(None, help="A head mesh (GLB, PLY, OBJ, STL...); or use --mannequin."),
    out: Path = typer.Option(
        ...,
        "--out",
        help="Output: a cloud (.ply, .pcd, .npy, .npz, .xyz; world frame), a 16-bit depth .png with its "
        "CameraInfo, or a ROS bag (.bag, .db3, .mcap; camera frame).",
    ),
    mannequin: bool = typer.Option(False, "--mannequin", help="Render the procedural mannequin head."),
    scale: float = typer.Option(1.0, "--scale", help="Metres per mesh unit (0.001 for a mesh in mm)."),
    mesh_up: str = typer.Option("z", "--mesh-up", help="The mesh's up axis: x, y, z, -x, ... or ux,uy,uz."),
    mesh_front: str = typer.Option("y", "--mesh-front", help="The direction the mesh's face looks along."),
    head_position: str = typer.Option(
        "0,0,0", "--head-position", help="Where the head centre goes, X,Y,Z m."
    ),
    yaw: float = typer.Option(0.0, "--yaw", help="Turn of the head about +z, degrees (0 faces the camera)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor noise."),
    sensor: str = typer.Option("kinect1", "--sensor", help="kinect1 | kinect2 | d435 (noise models)."),
    frames: int = typer.Option(
        1, "--frames", help="Frames to record (bags: one message each, seeds S, S+1...)."
    ),
    table: bool = typer.Option(True, "--table/--no-table", help="Put the mannequin on its base on a table."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="The sensor's noise (off: true depths)."),
    distance: float = typer.Option(
        PAPER_CAMERA_DISTANCE_M, "--distance", help="Camera distance from the head position, m."
    ),
    elevation: float = typer.Option(
        PAPER_CAMERA_ELEVATION_DEG, "--elevation", help="Camera's downward viewing angle, degrees."
    ),
) -> None:
    """Render depth frames of a head with a virtual sensor (paper §VII-A set-up); writes the frame
    and its ground truth in OUT.truth.json (and OUT.camera2world.json for camera-frame outputs)."""
    from knitcap.checks import check_float, check_int, check_positive, check_seed
    from knitcap.fileio import output_target
    from knitcap.head.camera import default_camera_pose
    from knitcap.head.scene import check_head_size, load_mesh, prepare_mesh, render_scene, write_scene
    from knitcap.head.sensors import get_sensor

    if mannequin == (mesh is not None):
        raise KnitcapError("give either a MESH file or --mannequin (exactly one)")
    scale = check_positive("--scale", scale, 1e4)
    yaw = check_float("--yaw", yaw, -360.0, 360.0)
    seed = check_seed("--seed", seed)
    frames = check_int("--frames", frames, 1, MAX_RENDER_FRAMES)
    distance = check_float("--distance", distance, 0.0, 10.0, low_open=True)
    elevation = check_float("--elevation", elevation, -89.0, 89.0)
    get_sensor(sensor)
    output_target(out, formats=SCENE_FORMATS, inputs={"MESH": mesh}, stdout=False)
    pos = _vector(head_position, "--head-position")
    if frames > 1 and out.suffix.lower() not in (".bag", ".db3", ".mcap"):
        raise KnitcapError(
            "--frames > 1 needs a ROS bag output (.bag, .db3, .mcap); other files hold one frame"
        )
    truth = None
    if mannequin:
        from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh
        from knitcap.head.model import check_human_semi_axes

        check_human_semi_axes(
            mannequin_head_model(scale).ellipsoid.semi_axes, f"--mannequin --scale {scale:g}"
        )
        m = prepare_mesh(
            mannequin_mesh(1.0, table=table), scale=scale, up=mesh_up, front=mesh_front, anchor="origin"
        )
        if mesh_up == "z" and mesh_front == "y":
            truth = mannequin_head_model(scale)
        source = f"mannequin(scale={scale})"
    else:
        assert mesh is not None
        m = prepare_mesh(load_mesh(mesh), scale=scale, up=mesh_up, front=mesh_front, anchor="top")
        check_head_size(m, str(mesh))
        source = str(mesh)
    cam = default_camera_pose(pos, distance=distance, elevation_deg=elevation)
    scenes = [
        render_scene(
            m,
            head_position=pos,
            yaw_deg=yaw,
            camera2world=cam,
            head_truth=truth,
            seed=seed + i,
            noise=noise,
            sensor=sensor,
        )
        for i in range(frames)
    ]
    scene = scenes[0]
    n = int(scene.frame.valid.sum())
    if n == 0:
        raise KnitcapError(
            "the camera sees nothing of the mesh (check --scale, --head-position, --distance, --mesh-up)"
        )
    written = write_scene(scene, out, mesh_source=source, extra_frames=[s.frame for s in scenes[1:]])
    vp = scene.frame.viewpoint
    i = scene.frame.intrinsics
    print(
        f"wrote {written} ({frames} frame(s), {n} valid points of {i.width} x {i.height}, {sensor}; "
        f"viewpoint {vp[0]:.3f},{vp[1]:.3f},{vp[2]:.3f} m)"
    )
    print(f"wrote {written}.truth.json (ground-truth poses)")
    if out.suffix.lower() in (".png", ".bag", ".db3", ".mcap"):
        print(f"wrote {written}.camera2world.json (extrinsics: camera_depth_optical_frame to world)")


@app.command("fit-head")
def fit_head_cmd(
    clouds: list[Path] = typer.Argument(
        ...,
        help="One input or several frames of one camera: a cloud (.ply, .pcd, .npy, .npz, .xyz), a 16-bit "
        "depth .png, or a ROS bag (.bag, .db3, .mcap). Several are fused.",
    ),
    out: Path = typer.Option(..., "--out", help="The knitcap.head/1 JSON file to write."),
    topic: str | None = typer.Option(None, "--topic", help="The bag's sensor_msgs/PointCloud2 topic."),
    frame: int | None = typer.Option(None, "--frame", help="The bag message to fit (0 = the first)."),
    frames: str | None = typer.Option(None, "--frames", help="Bag messages K:L (K to L-1) to fuse and fit."),
    camera_info: Path | None = typer.Option(
        None, "--camera-info", help="CameraInfo JSON of a depth .png (default: DEPTH.png.camera_info.json)."
    ),
    extrinsics: Path | None = typer.Option(
        None,
        "--extrinsics",
        help="CAM2BASE.json: the camera's pose in the robot's base frame; the head is written there.",
    ),
    roi: str | None = typer.Option(
        None, "--roi", help="Region of interest xmin,xmax,ymin,ymax,zmin,zmax (m)."
    ),
    up: str | None = typer.Option(
        None, "--up", help="The cloud's up axis: x, y, z, -x, ... or ux,uy,uz (default z)."
    ),
    viewpoint: str | None = typer.Option(
        None, "--viewpoint", help="Camera position X,Y,Z (default: the file's)."
    ),
    face_toward: str | None = typer.Option(
        None, "--face-toward", help="The face's direction X,Y,Z if you know it (the cloud's frame)."
    ),
    units: str = typer.Option("m", "--units", help="Units of a cloud file: m or mm."),
    back: str = typer.Option(
        "outline",
        "--back",
        help="The unseen back of the head: outline (the head's outline in the image and the free "
        "space past the head, the points weighed by their footprints; default) | silhouette (the "
        "free space only) | prior (head proportions) "
        "| both | no-return (the silhouette and the pixels without a reading) | paper (b = c = 3/4 "
        "d_vert, not optimised).",
    ),
    outline_weight: float | None = outline_weight_option(),
    no_triaxial: bool = no_triaxial_option(),
    rim_incidence: float | None = rim_incidence_option(),
    no_mirror: bool = typer.Option(
        False,
        "--no-mirror",
        help="Keep the face's symmetry plane as the paper's measure chose it (default: turned about "
        "the skull's centre by mirroring the nose region).",
    ),
    refuse_hidden_nose: bool = typer.Option(
        False,
        "--refuse-hidden-nose",
        help="Refuse a face whose nose may be in a hole of the data (default: fit it and warn).",
    ),
    generations: int = generations_option(),
    max_generations: int | None = max_generations_option(),
    popsize: int = typer.Option(8, "--popsize", help="Active-CMA-ES population (lambda)."),
    max_points: int = typer.Option(
        MAX_POINTS_DEFAULT, "--max-points", help="Upper-head points CMA-ES evaluates."
    ),
    seed: int = typer.Option(1, "--seed", help="Seed of CMA-ES and of the point subsample."),
    plot: Path | None = typer.Option(None, "--plot", help="Also write a Fig. 4-style figure (.png)."),
    history: Path | None = typer.Option(None, "--history", help="Also write the RMSD per generation (.csv)."),
    frame_id: str | None = typer.Option(
        None, "--frame-id", help="Name of the cloud's frame (default: the bag's or CameraInfo's, else world)."
    ),
) -> None:
    """Fit the head ellipsoid to a depth cloud (paper §III) and write the head file that
    ``knitcap trajectory --head`` reads."""
    import numpy as np

    from knitcap.checks import check_choice, check_int, check_seed
    from knitcap.cli.common import status
    from knitcap.fileio import FIGURE_FORMATS, check_distinct, output_target
    from knitcap.head.cloud_io import load_cloud
    from knitcap.head.frames import check_frame_id, load_extrinsics
    from knitcap.head.model import head_json
    from knitcap.head.pipeline import fit_head
    from knitcap.head.prior import back_options
    from knitcap.head.rosbag import parse_frames
    from knitcap.head.segment import parse_roi

    generations, max_generations = check_budget(generations, max_generations)
    popsize = check_int("--popsize", popsize, 2, MAX_POPSIZE)
    max_points = check_int("--max-points", max_points, 50, MAX_POINTS)
    seed = check_seed("--seed", seed)
    units = check_choice("--units", units, ("m", "mm"))
    if frame_id is not None:
        check_frame_id(frame_id, "--frame-id")
    inputs = {"CLOUDS": clouds, "--camera-info": camera_info, "--extrinsics": extrinsics}
    target = output_target(out, formats=(Format("json", (".json",)),), inputs=inputs, stdout=False)
    figure = history_target = None
    if plot is not None:
        figure = output_target(plot, formats=FIGURE_FORMATS, inputs=inputs, option="--plot", stdout=False)
    if history is not None:
        history_target = output_target(
            history, formats=(Format("csv", (".csv",)),), inputs=inputs, option="--history", stdout=False
        )
    check_distinct(target, figure, history_target)
    selection = parse_frames(frame, frames) if (frame is not None or frames is not None) else None
    vp = None
    if viewpoint is not None:  # in the cloud file's units (metres or millimetres)
        vp = _vector(viewpoint, "--viewpoint", bound=1000 * MAX_COORDINATE, unit="(the cloud's units)")
    toward = _vector(face_toward, "--face-toward", nonzero=True) if face_toward is not None else None
    box = parse_roi(roi) if roi is not None else None
    cam2base = load_extrinsics(extrinsics) if extrinsics is not None else None
    pc = load_cloud(
        clouds,
        units=units,
        up=up,
        viewpoint=vp,
        topic=topic,
        frames=selection,
        camera_info=camera_info,
        extrinsics=cam2base,
        frame_id=frame_id,
    )
    for w in pc.warnings:
        _warn(w)
    if not pc.viewpoint_known and back in ("outline", "silhouette", "no-return", "both"):
        _warn(
            f"{pc.source}: no viewpoint (the camera's position) in the cloud or on the command line, so "
            f"--back {back} has no rays from the camera to use"
            + (
                " (only the prior sizes the back)"
                if back == "both"
                else " (the paper's b = c = 3/4 d_vert sizes the back)"
            )
            + "; give --viewpoint X,Y,Z"
        )
    head = fit_head(
        pc,
        roi=box,
        generations=generations,
        max_generations=max_generations,
        popsize=popsize,
        max_points=max_points,
        seed=seed,
        face_toward=toward,
        mirror=not no_mirror,
        refuse_hidden_nose=refuse_hidden_nose,
        **back_options(back, outline_weight, triaxial=not no_triaxial, rim_incidence=rim_incidence),
    )
    e = head.ellipsoid
    alpha, beta, gamma = (float(np.degrees(x)) for x in e.angles)
    fit = head.extra["fit"]
    face = head.extra["face"]
    target.write_text(head_json(head))
    print(f"wrote {target.display} (frame {head.frame_id}; {pc.n_frames} frame(s) from {pc.source})")
    print(f"  centre      {e.center[0]:.4f} {e.center[1]:.4f} {e.center[2]:.4f} m")
    print(f"  semi-axes   a {e.a * 1000:.1f}  b {e.b * 1000:.1f}  c {e.c * 1000:.1f} mm")
    print(f"  angles      alpha {alpha:.1f}  beta {beta:.1f}  gamma {gamma:.1f} deg")
    print(f"  nose tip    {head.nose_tip[0]:.4f} {head.nose_tip[1]:.4f} {head.nose_tip[2]:.4f} m")
    print(
        f"  face        {face['method']}, confidence {face['confidence']:.2f}, "
        f"{face['angle_to_camera_deg']:.0f} deg from the camera"
    )
    print(
        f"  upper-head RMSD {head.extra['rmsd_upper_head'] * 1000:.2f} mm "
        f"over {fit['n_upper_head_points']} points "
        f"({fit['n_head_points']} head points; {fit['timings_s']['total']:.2f} s)"
    )
    tri = head.extra.get("triaxial")
    if tri is not None or fit.get("outline_rays"):
        rim = fit.get("rim_incidence_deg")
        rim_text = (
            "outline rays graze the head"
            if rim is None or rim >= 90.0
            else f"outline at {rim:.0f} deg of incidence "
            + ("(measured)" if fit.get("rim_measured") else "(given)")
        )
        shape = ""
        if tri is not None:
            ta = [1000 * x for x in tri["semi_axes"]]
            shape = (
                f"refined triaxial a {ta[0]:.1f}  b {ta[1]:.1f}  c {ta[2]:.1f} mm, "
                "spheroid taken above the nose; "
            )
        print(f"  back        {shape}{rim_text}")
    turned = face.get("mirror")
    if turned and turned.get("n_points"):
        print(
            f"  plane       turned {turned['turn_deg']:+.1f} deg about the skull's centre by mirroring "
            f"(trimmed mirror distance {turned['score_start_mm']:.2f} -> {turned['score_mm']:.2f} mm)"
        )
    if face["method"] == "toward":
        _warn(
            f"the face was taken on the word of --face-toward: its confidence {face['confidence']:.2f} is "
            "below the face model's threshold (is the nose in the data? check the fit with --plot)"
        )
    hole = face.get("nose_hole") or {}
    if hole.get("checked"):
        ahead = hole.get("hidden_ahead_mm")
        print(
            f"  nose hole   {hole['n_holes']} hole(s) in the head's image wide enough to hide a nose tip; "
            + (
                "nothing hidden ahead of the tip found"
                if ahead is None
                else f"hidden up to {ahead:.0f} mm ahead"
            )
        )
    if hole.get("nose_may_be_hidden"):
        _warn(
            f"the nose may be in a hole of the data (the camera saw nothing up to "
            f"{hole['hidden_ahead_mm']:.0f} mm ahead of the nose tip found): check the fit with --plot, "
            "or fuse several frames"
            + ("" if toward is not None else "; --refuse-hidden-nose refuses such a face")
        )
    if fit.get("outline_rays"):
        print(f"  outline     {fit['outline_rays']} rays graze the head (--back outline)")
    if fit.get("footprint_weights"):
        print(
            f"  points      {fit['n_objective_points']} weighed by their footprints, "
            f"{fit['n_flying_pixels']} flying pixels left out"
        )
    if history_target is not None:
        rows = ["generation,rmsd_m"] + [f"{i},{v:.9g}" for i, v in enumerate(head.extra["rmsd_history"])]
        history_target.write_text("\n".join(rows) + "\n")
        status(f"wrote {history_target.display}")
    if figure is not None:
        from knitcap.head.outline import outline_rays
        from knitcap.head.plot import plot_head_fit
        from knitcap.head.segment import segment_head

        rim = None
        # the whole outline the fit drew its (at most 600) rays from, in the fitting frame
        if fit.get("outline_rays"):
            seg = segment_head(pc.points, pc.viewpoint, roi=box)
            rim = (
                outline_rays(
                    pc.points,
                    seg.head_index,
                    pc.viewpoint,
                    pixels=pc.pixels,
                    shape=pc.image_shape,
                    max_rays=10**6,
                ).ends
                @ pc.cloud2fit
            )
        with figure.writing() as tmp:
            plot_head_fit(head, pc.points @ pc.cloud2fit, tmp, outline=rim)
        status(f"wrote {figure.display}")
