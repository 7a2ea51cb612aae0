"""The demo's cloth stages (:mod:`knitcap.demo`): learning, the evaluation as rates, the eye uncovering.

Every claim is a rate over seeded randomised trials with its Wilson interval, printed beside the
command that reproduces it (the learned controls at full precision in it); a single rollout is shown
as an example only, and what the report says of it is read from the simulation's state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from knitcap.policy.spline import Policy

EVAL_TRIALS = 60
"""Evaluation trials of the learned policy: the first 10 are the paper's 10 runs (§VII-C)."""
PAPER_TRIALS = 10
UNCOVER_TRIALS = 20
OVERPULL = 0.05
"""m the cap is pulled past the front pole before the eye uncovering (the robot's habit, §VIII)."""


def rate_text(r: dict[str, Any]) -> str:
    """``0.90 [0.80, 0.95] (54/60)``: a rate, its 95 % Wilson interval and the counts."""
    lo, hi = r["ci95"]
    return f"{r['rate']:.2f} [{lo:.2f}, {hi:.2f}] ({r['k']}/{r['n']})"


def controls_text(controls: Any) -> str:
    """Control points at full precision (``repr`` of each float), comma-separated for --controls."""
    return ",".join(repr(float(x)) for x in controls)


def majority_generation(history: list[dict[str, Any]]) -> int | None:
    """The first generation in which more than half of the real rollouts succeeded (f <= -10 by
    eq. 5), the robot's stop rule; None if none did."""
    for rec in history:
        told = [f for f in (rec.get("told_f") or []) if f is not None]
        if told and 2 * sum(f <= -10.0 for f in told) > len(told):
            return int(rec["gen"])
    return None


class ClothStages:
    """Stages 3-5 of the demo (mixed into :class:`knitcap.demo._Stages`)."""

    out: Path
    seed: int
    report: Any
    result: Any
    eval_trials: int = EVAL_TRIALS
    uncover_trials: int = UNCOVER_TRIALS

    # provided by knitcap.demo._Stages, which this class is mixed into
    number: Callable[..., None]
    file: Callable[[str, Path], Path]
    echo: Callable[[str], None]

    def world_params(self) -> dict[str, Any]:
        """The cloth world of the demo: the true mannequin (its mesh) as the physics head, the
        fitted ellipsoid as the policy head, the robot's variability on (the default)."""
        return {
            "head": str(self.out / "true-head.json"),
            "policy_head": str(self.out / "head.json"),
            "shape": "mannequin",
        }

    def params_flags(self) -> str:
        return " ".join(f"--param {k}={v}" for k, v in self.world_params().items())

    # ------------------------------------------------------------------ 3. learning
    def learn(self, workers: int, max_rollouts: int) -> tuple[Any, Any, Any]:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from knitcap.learn.config import SessionConfig
        from knitcap.learn.session import LearningSession
        from knitcap.store import Store
        from knitcap.studies.session_figure import plot_session
        from knitcap.worlds.base import make_world

        params = self.world_params()
        world = make_world("cloth", **params, workers=workers)
        store = Store(self.file("store", self.out / "demo.sqlite"))
        # The budget the paper's robot needed (72 rollouts); the robot's majority rule is kept as a
        # record: under the variability one lucky generation can meet it long before the mean is good.
        cfg = SessionConfig().replace(seed=self.seed, stop_rule="budget", max_rollouts=max_rollouts)
        stored = {k: str(Path(v).resolve()) if k != "shape" else v for k, v in params.items()}
        session = LearningSession.create(world, cfg, store, world_name="cloth", world_params=stored)
        t0 = time.perf_counter()
        with Progress(
            TextColumn("[3/6] learning in the cloth world"),
            BarColumn(),
            TextColumn("{task.completed} rollouts"),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
        ) as bar:
            task = bar.add_task("learn", total=max_rollouts, info="")

            def progress(s: Any) -> None:
                bar.update(task, completed=s.n_rollouts, info=f"generation {s.generation}")

            result = session.run(progress=progress)
        wall = time.perf_counter() - t0
        plot_session(store, session.id, self.file("fig10", self.out / "fig10-fig9-session.png"))
        flat = cfg.to_flat()
        cmd = (
            f"knitcap learn --world cloth --head {params['head']} --policy-head {params['policy_head']} "
            f"--seed {self.seed} --stop-rule budget --max-rollouts {max_rollouts} --db demo.sqlite "
            f"(the demo's session: knitcap sessions show {session.id} --db demo.sqlite)"
        )
        majority = majority_generation(result.history)
        self.number("rollouts", "rollouts (the budget)", result.rollouts, "", cmd, "72")
        self.number("generations", "generations", result.generations, "", cmd, "8")
        self.number(
            "majority_generation",
            "first generation in which more than half succeeded (the robot's stop rule)",
            majority if majority is not None else "none",
            "",
            cmd,
            "8",
        )
        self.number("stop_reason", "stop reason", result.stop_reason or "", "", cmd)
        self.number("learn_s", "learning wall time", round(wall, 1), "s", cmd)
        controls = [float(x) for x in result.mean]
        self.number(
            "learned_controls", "learned control points (CMA mean, full precision)", controls, "rad", cmd
        )
        self.result.numbers["session_config"] = flat
        self.result.numbers["world_params"] = params
        self.result.numbers["world"] = {
            "params": world.params.to_dict(),
            "variability": world.variability.to_dict(),
        }
        sec = self.report.section("3. Learning in the cloth world (§V, §VII-C)")
        rule = (
            f"the robot's stop rule (more than half of a generation successful) was first met in generation "
            f"{majority}"
            if majority is not None
            else "no generation had more than half successful (the robot's stop rule)"
        )
        sec.paragraphs.append(
            f"Session {session.id} in {self.out / 'demo.sqlite'}: {result.rollouts} rollouts in "
            f"{result.generations} generations, the budget the paper's robot needed (72 rollouts in 8 "
            f"generations of 9); {rule}. The physics head is the true mannequin, the policy space the "
            "fitted ellipsoid; every rollout draws what varies on a real robot from its seed (the cap's "
            "placement in the hands, the friction on the head and the fingertips, the cap's size and "
            "stiffness, the perceived head), so one lucky generation can meet the robot's rule while the "
            "mean is still poor: the demo spends the budget and evaluates the mean it ends with."
        )
        sec.figures.append(
            (
                self.out / "fig10-fig9-session.png",
                "Fig. 10: average reward per generation; Fig. 9: the first, a failing and the final path",
            )
        )
        self.echo(
            f"[3/6] learned for {result.rollouts} rollouts ({result.generations} generations, {wall:.0f} s); "
            f"{rule}"
        )
        return world, store, result

    # ------------------------------------------------------------------ 4. evaluation
    def evaluate(self, controls: list[float], workers: int) -> dict[str, Any]:
        from knitcap.studies.cloth.evaluate import evaluate_policy

        s = evaluate_policy(
            None,
            self.world_params(),
            controls,
            trials=self.eval_trials,
            seed=self.seed,
            workers=max(1, workers),
        )
        first = s["first_10"]
        cmd = (
            f"knitcap study cloth-evaluate --controls {controls_text(controls)} --trials {self.eval_trials} "
            f"--seed {self.seed} {self.params_flags()}"
        )
        self.number(
            "eval_success_10",
            f"success rate, the paper's {PAPER_TRIALS} runs [95 % CI]",
            rate_text(first["success"]),
            "",
            cmd + " (its first 10 trials)",
            "1.00 (10/10)",
        )
        self.number(
            "eval_success",
            f"success rate over {self.eval_trials} trials [95 % CI]",
            rate_text(s["success"]),
            "",
            cmd,
        )
        self.number(
            "eval_perfect",
            f"perfect rate over {self.eval_trials} trials [95 % CI]",
            rate_text(s["perfect"]),
            "",
            cmd,
            "0.5 (5/10)",
        )
        self.result.numbers["evaluation"] = {
            k: s[k] for k in ("trials", "counts", "success", "perfect", "first_10", "rows")
        }
        for label in ("perfect", "successful", "slip", "release"):
            self.result.numbers[f"eval_{label}"] = s["counts"][label]
        sec = self.report.section("4. Evaluating the optimised policy (§VII-C)")
        sec.paragraphs.append(
            f"The final CMA mean rolled out {self.eval_trials} times, trial j with its own seed (its "
            f"conditions drawn as in learning); the first {PAPER_TRIALS} are the paper's 10 runs (its robot: "
            "5 perfect, 5 successful). Rates with 95 % Wilson intervals; the command in the table of numbers "
            "reproduces them."
        )
        c = s["counts"]
        sec.tables.append(
            (
                [
                    "trials",
                    "perfect",
                    "successful",
                    "failed (slip)",
                    "failed (release)",
                    "success rate [95 % CI]",
                ],
                [
                    [
                        PAPER_TRIALS,
                        first["counts"]["perfect"],
                        first["counts"]["successful"],
                        first["counts"]["slip"],
                        first["counts"]["release"],
                        rate_text(first["success"]),
                    ],
                    [
                        self.eval_trials,
                        c["perfect"],
                        c["successful"],
                        c["slip"],
                        c["release"],
                        rate_text(s["success"]),
                    ],
                ],
            )
        )
        self.echo(
            f"[4/6] evaluation of the optimised policy: success {rate_text(first['success'])} in the paper's "
            f"{PAPER_TRIALS}, {rate_text(s['success'])} in {self.eval_trials} trials"
        )
        return s

    # ------------------------------------------------------------------ 5. eye uncovering + clips
    def uncover(self, world: Any, controls: list[float], workers: int) -> dict[str, Any]:
        from knitcap.studies.cloth.evaluate import evaluate_policy
        from knitcap.worlds.cloth.render import record_rollout, write_clip
        from knitcap.worlds.cloth.uncover import UncoverParams, uncover_eyes

        policy = Policy(np.asarray(controls, float))
        params = UncoverParams()
        sec = self.report.section("5. The eye-uncovering motion (§VIII), and example clips")
        s = evaluate_policy(
            None,
            self.world_params(),
            controls,
            trials=self.uncover_trials,
            seed=self.seed,
            uncover={},
            overpull=OVERPULL,
            workers=max(1, workers),
        )
        u = s["uncover"]
        # the example: the first trial that needed the motion (else the first trial)
        needed = [
            r for r in s["rows"] if r["uncover_performed"] == "1" and float(r["eye_coverage_before"]) > 0.1
        ]
        example_seed = int((needed or s["rows"])[0]["seed"])
        gif = self.file("clip", self.out / "final-rollout.gif")
        outcome = record_rollout(world, policy, gif, seed=example_seed, fps=8, width=320, height=256)
        what = outcome.label
        if outcome.label == "failed":
            where = "slipped" if outcome.details.get("slip") else "fell off at the release"
            what = f"failed ({where} at theta = {outcome.theta_fail:.2f} rad)"
        caption = (
            f"An example (not a result): the optimised policy in evaluation trial "
            f"{int((needed or s['rows'])[0]['trial'])} (seed {example_seed}), without the over-pull: {what}"
        )
        sec.figures.append((gif, caption))
        cmd = (
            f"knitcap study cloth-evaluate --controls {controls_text(controls)} "
            f"--trials {self.uncover_trials} --seed {self.seed} --uncover '{{}}' --overpull {OVERPULL} "
            f"{self.params_flags()}"
        )
        self.number(
            "uncover_success",
            "eyes uncovered with the cap still on, in the trials that needed it [95 % CI]",
            rate_text(u["success_when_needed"]),
            "",
            cmd,
        )
        self.number(
            "uncover_success_all",
            f"the same over all {self.uncover_trials} over-pulled trials [95 % CI]",
            rate_text(u["success_all_trials"]),
            "",
            cmd,
        )
        self.number(
            "uncover_cap_on_after",
            "cap still on after the motion [95 % CI]",
            rate_text(u["cap_on_after"]),
            "",
            cmd,
        )
        self.result.numbers["uncover"] = u
        self.result.numbers["uncover_params"] = params.to_dict()
        # An example motion, filmed; what the report says of it is read from the state.
        ex = uncover_eyes(world, policy, params, example_seed, overpull=OVERPULL, frames_fps=8.0)
        if ex.frames:
            write_clip(list(ex.frames), self.file("uncover_clip", self.out / "eye-uncovering.gif"), 8.0)
        state = (
            f"the cap {'stayed on the head' if ex.on_head_after else 'came off the head'} (crown coverage "
            f"{ex.crown_coverage_after:.2f}), eye coverage {ex.covered_before:.2f} before and "
            f"{ex.covered_after:.2f} after: {'a success' if ex.success else 'a failure'}"
            if ex.performed
            else f"no motion ({ex.reason})"
        )
        if ex.frames:
            sec.figures.append(
                (self.out / "eye-uncovering.gif", f"An example motion (seed {example_seed}): {state}")
            )
        self.result.numbers["uncover_example"] = {"seed": example_seed, **ex.to_dict()}
        self.result.numbers["uncover_rows"] = s["rows"]
        sec.paragraphs.append(
            f"The cap is pulled {OVERPULL * 100:.0f} cm too far over the face (the robot's habit that "
            "§VIII reports: the simulated cap does not cover the eyes by itself); the robot grasps it at "
            "the highest point of the fabric on the symmetry plane of the perceived head and pulls it back "
            f"{params.length * 100:.0f} cm at {np.degrees(params.angle):.0f}° above the horizontal at "
            f"{params.speed:.2f} m/s (the pull chosen by the search of knitcap study cloth-uncover); "
            "then the head nods. Success: the cap still on the head and at most "
            f"{params.threshold:.0%} of the eyes covered. In {u['performed']} of {self.uncover_trials} "
            f"trials the cap was on after the over-pull, in {u['needed']} it covered the eyes: there the "
            f"motion succeeded in {rate_text(u['success_when_needed'])}; the cap stayed on in "
            f"{rate_text(u['cap_on_after'])} of the motions. In the example clip {state}."
        )
        self.echo(
            f"[5/6] eye uncovering: success {rate_text(u['success_when_needed'])} where it was needed; "
            f"example (seed {example_seed}): {state}"
        )
        return u
