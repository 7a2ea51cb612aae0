"""The demo behind ``make demo``: the paper's whole pipeline on embedded defaults, into one folder.

1. §III: the procedural mannequin on a table, seen by the virtual Kinect (45° down, 0.9 m); the
   head ellipsoid fitted to that one cloud (Figs. 4 and 7), compared with the ground truth.
2. §IV: the head-centric policy space on the *fitted* ellipsoid: a trajectory of both hands in
   every export format, with its figure.
3. §V, §VII-C: a learning session in the MuJoCo cloth world with the paper's method (Active-CMA-ES,
   N = 6, sigma0 = pi/8, kNN preselection from 60 with k = 2, c_contact = 0.1) until the robot's stop
   rule (more than half of a generation successful or perfect). The physics head is the true
   mannequin; the policy space is the fitted ellipsoid, as on a real robot, so perception errors
   count. Every rollout is in ``demo.sqlite``.
4. The optimised policy (the final CMA mean) rolled out over 60 seeded randomised trials, the first
   10 the paper's 10 runs (§VII-C): success and perfect rates with Wilson intervals.
5. §VIII: the eye-uncovering motion after an over-pulled cap, over 20 trials: the rate at which the
   eyes end uncovered with the cap still on; an example clip, described from the simulation's state.
6. The report: ``report.html`` (self-contained) and ``report.md``, figures as PNG, example clips, and
   a table of every number with the command that reproduces it; ``numbers.json`` holds the controls
   and every parameter at full precision.

Every rollout draws what varies on a real robot from its seed (:mod:`knitcap.worlds.cloth.variability`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.demo.cloth import EVAL_TRIALS, UNCOVER_TRIALS, ClothStages
from knitcap.fileio import write_bytes_atomic
from knitcap.head.model import HeadModel, save_head
from knitcap.policy.export import FORMATS, save_trajectory
from knitcap.policy.plot import plot_trajectory
from knitcap.policy.spline import Policy
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.report import Report

DEMO_CONTROLS = (0.9, 0.8, 0.7, 0.7, 0.8, 0.9)  # rad: the policy-space illustration


@dataclass
class DemoResult:
    """What the demo wrote and measured."""

    out: Path
    files: dict[str, Path] = field(default_factory=dict)
    numbers: dict[str, Any] = field(default_factory=dict)
    report: Path | None = None


class _Stages(ClothStages):
    """Each stage prints one line, records its numbers and figures, and feeds the report."""

    def __init__(self, out: Path, echo: Callable[[str], None], seed: int) -> None:
        self.out = out
        self.echo = echo  # type: ignore[method-assign]
        self.seed = seed
        self.result = DemoResult(out=out)
        self.report = Report(
            "knitcap demo: a knit cap learned onto a mannequin",
            intro=(
                "The whole pipeline of 'Learning to Put On a Knit Cap in a Head-centric Policy Space' "
                f"on embedded defaults (seed {seed}): one depth cloud of a mannequin to a head ellipsoid "
                "(§III), the head-centric policy space on it (§IV), Active-CMA-ES with kNN preselection "
                "in a MuJoCo cloth simulation until the robot's stop rule (§V, §VII-C), the evaluation "
                "of the optimised policy, and the eye-uncovering motion (§VIII). Every claim about the "
                "simulation is a rate over seeded randomised trials with a 95 % Wilson interval; single "
                "rollouts are shown as examples only."
            ),
        )

    def number(
        self, key: str, name: str, value: Any, unit: str = "", command: str = "", paper: str = ""
    ) -> None:
        self.result.numbers[key] = value
        self.report.number(name, value, unit, command, paper)

    def file(self, key: str, path: Path) -> Path:
        self.result.files[key] = path
        return path

    # ------------------------------------------------------------------ 1. perception
    def perceive(self) -> tuple[HeadModel, HeadModel]:
        from knitcap.head.cloud_io import load_cloud
        from knitcap.head.mannequin import mannequin_head_model, mannequin_mesh
        from knitcap.head.pipeline import fit_head
        from knitcap.head.plot import plot_head_fit, plot_rmsd_history
        from knitcap.head.scene import prepare_mesh, render_scene, write_scene

        t0 = time.perf_counter()
        mesh = prepare_mesh(mannequin_mesh(1.0, table=True), anchor="origin")
        scene = render_scene(mesh, head_truth=mannequin_head_model(1.0), seed=self.seed)
        cloud = self.file("cloud", self.out / "cloud.ply")
        write_scene(scene, cloud, mesh_source="mannequin(scale=1.0)")
        pc = load_cloud(cloud)
        head = fit_head(pc, seed=self.seed)
        save_head(head, self.file("head", self.out / "head.json"))
        assert scene.head_truth is not None
        save_head(scene.head_truth, self.file("true_head", self.out / "true-head.json"))
        plot_head_fit(head, pc.points @ pc.cloud2fit, self.file("fig4", self.out / "fig4-head-fit.png"))
        plot_rmsd_history(
            np.asarray([head.extra["rmsd_history"]]), self.file("fig7", self.out / "fig7-rmsd.png")
        )
        truth = scene.head_truth
        assert truth is not None
        e, t = head.ellipsoid, truth.ellipsoid
        cmd_render = "knitcap render-depth --mannequin --table --seed 1 --out cloud.ply"
        cmd_fit = "knitcap fit-head cloud.ply --out head.json --plot fig4-head-fit.png"
        self.number(
            "n_points", "valid points in the depth frame", int(scene.frame.valid.sum()), "", cmd_render
        )
        self.number(
            "rmsd_mm",
            f"upper-head RMSD after {head.extra['fit']['generations_run']} generations",
            round(head.extra["rmsd_upper_head"] * 1e3, 2),
            "mm",
            cmd_fit,
            "2.61",
        )
        self.number(
            "center_error_mm",
            "fitted centre to true centre",
            round(float(np.linalg.norm(e.center - t.center)) * 1e3, 2),
            "mm",
            cmd_fit,
        )
        for i, name in enumerate("abc"):
            self.number(
                f"{name}_mm",
                f"semi-axis {name} (true {t.semi_axes[i] * 1e3:.1f} mm)",
                round(float(e.semi_axes[i]) * 1e3, 1),
                "mm",
                cmd_fit,
            )
        if head.nose_tip is not None and truth.nose_tip is not None:
            self.number(
                "nose_error_mm",
                "nose-tip error",
                round(float(np.linalg.norm(head.nose_tip - truth.nose_tip)) * 1e3, 2),
                "mm",
                cmd_fit,
            )
        self.number("fit_s", "perception wall time (render + fit)", round(time.perf_counter() - t0, 2), "s")
        sec = self.report.section("1. The head model from one depth cloud (§III)")
        sec.paragraphs.append(
            "The procedural mannequin on a table is rendered by a virtual Kinect v1 (640 x 480, 0.9 m away, "
            "45° down, with the Nguyen-Izadi-Lovell noise model). The head is the largest connected region, "
            "the symmetry plane and the nose tip come from range images and nose-template matching, the tilt "
            "from a cylinder fit, the initial oblate spheroid from head proportions (eq. 1), refined by "
            "Active-CMA-ES on the mean squared Eberly distance of the upper-head points."
        )
        sec.figures += [
            (self.out / "fig4-head-fit.png", "Fig. 4: the fitted ellipsoid and its axes over the cloud"),
            (self.out / "fig7-rmsd.png", "Fig. 7: RMSD of the upper-head points per generation"),
        ]
        self.echo(
            f"[1/6] head fitted: RMSD {head.extra['rmsd_upper_head'] * 1e3:.2f} mm, semi-axes "
            f"{e.a * 1e3:.1f} x {e.b * 1e3:.1f} x {e.c * 1e3:.1f} mm "
            f"(truth {t.a * 1e3:.0f} x {t.b * 1e3:.0f} "
            f"x {t.c * 1e3:.0f}), centre off by {self.result.numbers['center_error_mm']:.1f} mm"
        )
        return head, truth

    # ------------------------------------------------------------------ 2. policy space
    def policy_space(self, head: HeadModel) -> None:
        policy = Policy(DEMO_CONTROLS)
        t0 = time.perf_counter()
        traj = DualArmTrajectory.from_policy(
            head.ellipsoid, policy, duration=10.0, samples=100, frame_id=head.frame_id
        )
        build_ms = (time.perf_counter() - t0) * 1e3
        for fmt in FORMATS:
            path = self.out / f"trajectory.{fmt if fmt != 'ros' else 'ros.json'}"
            save_trajectory(traj, path, fmt)
            self.file(f"trajectory_{fmt}", path)
        plot_trajectory(
            traj,
            head.ellipsoid,
            self.file("trajectory_plot", self.out / "trajectory.png"),
            title="A policy on the fitted head: path and hand frames",
        )
        cmd = "knitcap trajectory --head head.json --controls 0.9,0.8,0.7,0.7,0.8,0.9 --out trajectory.json"
        self.number(
            "trajectory_ms", "100-pose trajectory of both hands, build time", round(build_ms, 2), "ms", cmd
        )
        self.number(
            "min_hand_distance_m",
            "minimum hand distance along it",
            round(float(traj.hand_distance().min()), 4),
            "m",
            cmd,
            "0.05",
        )
        sec = self.report.section("2. The head-centric policy space (§IV)")
        sec.paragraphs.append(
            "theta runs from the back pole to the front pole, phi = B(theta) is a clamped cubic B-spline of "
            "N = 6 control points; eq. (2) places both hands, eqs. (3)-(4) give their frames; the safety "
            "constraints keep the hands 5 cm apart and limit the pull vector and the forearm angle. The "
            "trajectory is exported as JSON, CSV, NPZ and ROS messages."
        )
        sec.figures.append(
            (self.out / "trajectory.png", "The path in the (theta, phi) plane and the hand frames")
        )
        self.echo(
            f"[2/6] policy space: 100 poses of both hands in {build_ms:.1f} ms; "
            f"exports in {self.out}/trajectory.*"
        )


def numbers_json(numbers: dict[str, Any]) -> str:
    """``numbers`` as JSON: floats at full precision (``repr``), NumPy values as Python ones, paths as
    text, a non-finite float as null."""

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if isinstance(v, np.ndarray):
            return clean(v.tolist())
        if isinstance(v, np.generic):
            return clean(v.item())
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, Path):
            return str(v)
        return v

    return json.dumps(clean(numbers), indent=2, allow_nan=False) + "\n"


def run_demo(
    out: Path,
    *,
    seed: int = 1,
    workers: int = 2,
    max_rollouts: int = 72,
    eval_trials: int = EVAL_TRIALS,
    uncover_trials: int = UNCOVER_TRIALS,
    echo: Callable[[str], None] = print,
) -> DemoResult:
    """Run every demo stage into ``out`` and write the report; returns what was written and measured.
    ``eval_trials`` and ``uncover_trials`` are the randomised trials of the evaluation and of the
    eye uncovering (fewer for a quick check; the rates' intervals widen)."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    st = _Stages(out, echo, seed)
    st.eval_trials, st.uncover_trials = eval_trials, uncover_trials
    head, _truth = st.perceive()
    st.policy_space(head)
    world, store, result = st.learn(workers, max_rollouts)
    try:
        controls = [float(x) for x in result.mean]
        st.evaluate(controls, workers)
        st.uncover(world, controls, workers)
    finally:
        world.close()
        store.close()
    st.number("demo_s", "demo wall time", round(time.perf_counter() - t0, 1), "s", "make demo")
    html_path, md_path = st.report.write(out)
    st.file("report_md", md_path)
    write_bytes_atomic(numbers_json(st.result.numbers).encode(), out / "numbers.json")
    st.result.report = html_path
    echo(f"[6/6] report: {html_path} (and {md_path.name}); numbers in {out / 'numbers.json'}")
    return st.result
