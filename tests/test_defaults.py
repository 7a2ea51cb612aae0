"""One value, one place: the defaults the CLI shows are the library's own (issue 13)."""

from __future__ import annotations

import inspect

import typer

from knitcap.cli import console_cmd, policy_cmd, world_cmd
from knitcap.console.core import Console
from knitcap.policy.timing import DEFAULT_DURATION_S
from knitcap.policy.trajectory import DualArmTrajectory
from knitcap.worlds.cloth.params import ClothParams


def _option_default(fn, name: str):
    default = inspect.signature(fn).parameters[name].default
    return default.default if isinstance(default, typer.models.OptionInfo) else default


def test_a_robot_path_lasts_the_same_everywhere() -> None:
    assert inspect.signature(DualArmTrajectory.from_policy).parameters["duration"].default == DEFAULT_DURATION_S
    assert _option_default(policy_cmd.trajectory_cmd, "duration") == DEFAULT_DURATION_S
    assert _option_default(console_cmd.console, "duration") == DEFAULT_DURATION_S
    assert inspect.signature(Console.__init__).parameters["duration"].default == DEFAULT_DURATION_S


def test_a_cloth_rollout_lasts_the_cloth_worlds_path_duration() -> None:
    assert world_cmd.DEFAULT_DURATION == ClothParams().path_duration
    assert _option_default(world_cmd.rollout_cmd, "duration") == ClothParams().path_duration
