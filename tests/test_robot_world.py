"""The robot as a world (paper §VII-C): its contract, as knitcap.worlds.base states it."""

from __future__ import annotations

import numpy as np
import pytest

from knitcap.errors import KnitcapError
from knitcap.learn.config import SessionConfig
from knitcap.learn.session import LearningSession
from knitcap.policy.spline import Policy
from knitcap.store import Store
from knitcap.worlds.base import BatchWorld, Describable, SuccessOracle, World
from knitcap.worlds.robot.sim import SimDriver
from knitcap.worlds.robot.world import ROBOT_WORLD, RobotWorld
from knitcap.worlds.toy import ToyWorld


def test_the_robot_world_keeps_its_contract(tmp_path) -> None:
    drv = SimDriver(ToyWorld.from_params(), speed=10.0, prepare_time=0.0)
    world = RobotWorld(drv)
    assert isinstance(world, World) and isinstance(world, Describable)
    assert not isinstance(world, SuccessOracle) and not isinstance(world, BatchWorld)
    assert world.name == ROBOT_WORLD == "robot"
    assert world.describe() == {"world": "robot", **drv.describe()}
    with pytest.raises(KnitcapError, match="console"):
        world.rollout(Policy(np.full(6, 1.0)), seed=1)
    # no success region: a session's auto stop rule is the paper's majority rule (§VII-C)
    store = Store(tmp_path / "s.sqlite")
    session = LearningSession.create(world, SessionConfig(seed=3), store, world_name=world.name)
    assert session.stop_rule == "majority"
    assert store.session(session.id).world == "robot"
    store.close()
    drv.close()
