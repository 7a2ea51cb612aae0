"""``knitcap rollout``: one rollout of a policy in a world (the toy, by default, or the cloth
simulation), with an optional video of the cloth world.

A rollout is an example, not a result: the cloth world varies from rollout to rollout (the cap's
placement, friction, the cap, perception), so the seed that drew its conditions is printed (given
with ``--seed``, or drawn and shown) and put in the JSON; the same seed gives the same rollout.
Rates over many seeds are ``knitcap study cloth-evaluate``. Heavy imports (MuJoCo) live inside the
command so that ``knitcap --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from knitcap.cli.app import app
from knitcap.cli.common import read_head
from knitcap.cli.options import parse_floats
from knitcap.errors import KnitcapError
from knitcap.worlds.base import DEFAULT_WORLD, WORLDS

#: the path duration of a cloth rollout (s): the cloth world's ``path_duration`` (its outcome map is
#: calibrated there; a robot's paths default to the slower knitcap.policy.timing.DEFAULT_DURATION_S,
#: which says why the two differ); a test checks that it equals ClothParams().path_duration
DEFAULT_DURATION = 2.5


def _check_clip(path: Path) -> int:
    """The number of frames in a written clip (a one-line error when it is missing or empty)."""
    if not path.exists() or path.stat().st_size == 0:
        raise KnitcapError(f"the video {path} was not written")
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as img:
            frames = int(getattr(img, "n_frames", 1))
    else:
        import imageio.v2 as imageio

        with imageio.get_reader(path) as reader:
            frames = sum(1 for _ in reader)
    if frames < 2:
        raise KnitcapError(f"the video {path} holds {frames} frame(s); expected a clip")
    return frames


@app.command("rollout")
def rollout_cmd(
    world: str = typer.Option(DEFAULT_WORLD, "--world", help=f"World to roll out in: {' | '.join(WORLDS)}."),
    controls: str = typer.Option(
        ...,
        "--controls",
        help="B-spline control points phi_1..phi_N in rad, e.g. 0.75,0.75,0.75,0.75,0.75,0.75",
    ),
    head: Path | None = typer.Option(None, "--head", help="Head model (knitcap.head/1 JSON); cloth only."),
    policy_head: Path | None = typer.Option(
        None, "--policy-head", help="Perceived head the path is planned on (cloth only; default --head)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", help="Seed of the rollout's random choices (drawn if not given)."
    ),
    duration: float = typer.Option(
        DEFAULT_DURATION, "--duration", help="Duration of the path (s); cloth only."
    ),
    deterministic: bool = typer.Option(
        False, "--deterministic", help="Cloth: the nominal world, nothing drawn from the seed (debugging)."
    ),
    video: Path | None = typer.Option(
        None, "--video", help="Film the rollout to FILE.gif or FILE.mp4 (cloth only)."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the outcome as JSON (last line)."),
) -> None:
    """Roll a policy out once and print its outcome and f (eqs. 5, 6)."""
    from knitcap.checks import check_float
    from knitcap.outcome import objective
    from knitcap.policy.spline import Policy
    from knitcap.worlds.base import make_world

    if world not in WORLDS:
        raise KnitcapError(f"unknown world {world!r}; choose one of {', '.join(WORLDS)}")
    policy = Policy(parse_floats(controls, "--controls"))
    check_float("--duration", duration, 0.0, 120.0, low_open=True)
    params: dict[str, Any] = {}
    if world == "cloth":
        params["path_duration"] = duration
        if head is not None:
            params["head"] = str(head)
        if policy_head is not None:
            params["policy_head"] = str(policy_head)
        if deterministic:
            params["variability"] = "none"
    else:
        given = [
            name
            for name, v in (("--head", head), ("--policy-head", policy_head), ("--video", video))
            if v is not None
        ]
        if deterministic:
            given.append("--deterministic")
        if duration != DEFAULT_DURATION:
            given.append("--duration")
        if given:
            raise KnitcapError(f"{', '.join(given)} only apply to the cloth world (--world cloth)")
    build = dict(params)
    for option, key, path in (("--head", "head", head), ("--policy-head", "policy_head", policy_head)):
        if path is not None:
            build[key] = read_head(path, option)
    if video is not None:
        from knitcap.fileio import Format, output_target
        from knitcap.worlds.cloth.render import check_video_path  # also makes MuJoCo default to EGL

        output_target(
            video,
            formats=(Format("gif", (".gif",), binary=True), Format("mp4", (".mp4",), binary=True)),
            inputs={"--head": head, "--policy-head": policy_head},
            option="--video",
            stdout=False,
        )
        check_video_path(video)
    from knitcap.seeds import resolve

    w = make_world(world, **build)  # its parameters checked, its libraries found
    seed = resolve(seed)  # the given seed, or a drawn one (printed), after every other check
    frames = None
    try:
        if video is not None:
            from knitcap.worlds.cloth.render import record_rollout

            outcome = record_rollout(w, policy, video, seed=seed)
            frames = _check_clip(video)
        else:
            outcome = w.rollout(policy, seed=seed)
    finally:
        close = getattr(w, "close", None)
        if callable(close):
            close()
    f = objective(outcome)
    if json_out:
        line = {
            "outcome": outcome.label,
            "theta_fail": outcome.theta_fail,
            "phi_mean": outcome.phi_mean,
            "f": f,
            "world": world,
            "seed": seed,
            "deterministic": deterministic,
            "controls": policy.controls.tolist(),
            "world_params": params,
            "video": None if video is None else str(video),
            "video_frames": frames,
            "details": outcome.details,
        }
        print(json.dumps(line))
        return
    where = "" if outcome.theta_fail is None else f" at theta = {outcome.theta_fail:.3f} rad"
    print(f"{world}: {outcome.label}{where}; phi_mean = {outcome.phi_mean:.3f} rad; f = {f:.3f}; seed {seed}")
    if world == "cloth":
        print("  one rollout is an example; rates over seeded trials: knitcap study cloth-evaluate")
    for key in ("peak_pinch_force", "rim_height", "rim_spread", "crown_coverage", "folded", "wall_time"):
        if key in outcome.details:
            print(f"  {key}: {outcome.details[key]}")
    if video is not None:
        print(f"  video: {video} ({frames} frames)")
