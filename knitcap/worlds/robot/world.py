"""The real robot as a world: a dual-arm robot behind a driver, labelled by a person (paper §VII-C).

### Description

"The robot closed the hands and moved to the starting pose at the back of the styrofoam head ...
and started to execute the corresponding trajectory" (§VII-C). A policy is the clamped cubic
B-spline phi = B(theta) of :class:`~knitcap.policy.spline.Policy`; its trajectory (eqs. 2-4, on the
session's head model) is executed by a :class:`~knitcap.worlds.robot.driver.RobotDriver` (``sim``,
``ros`` or ``command``). Nothing is simulated here: what happens to the cap happens on the robot
(or, with the sim driver, in the world behind it).

### Outcome (what counts as success)

A person decides (:func:`~knitcap.worlds.robot.labels.outcome_from_label`): *failed*,
*successful* (r_success = 10) or *perfect* (r_success = 20). theta_fail is theta at the moment the
operator pressed STOP, pi for a failure without a STOP (the cap dropped at the release), or the
theta the robot reached when it ended the path early. phi_mean is the policy's mean azimuth
(eq. 6). A stopped rollout can only be *failed*.

### Randomness

The world adds none: the robot and the cap are what they are. Each rollout still has a seed (the
session's stream ``[seed, 3, rollout index]``, an evaluation trial's ``[seed, 7, evaluation,
trial]``), handed to the driver's ``prepare``: the sim driver uses it for its world's own noise,
and the command driver passes it to the robot program as ``KNITCAP_SEED``.

### Parameters

``driver``: the :class:`~knitcap.worlds.robot.driver.RobotDriver` (``sim``, ``ros`` or ``command``,
:data:`knitcap.worlds.robot.DRIVERS`), an object with connections and processes rather than
plain JSON, so the robot is not made by :func:`knitcap.worlds.base.make_world`: ``knitcap
console`` builds the driver from its options. A robot session stores, as its world parameters,
the head its trajectories are made for and the trajectory's duration and poses.

### The contract (:mod:`knitcap.worlds.base`)

* :class:`~knitcap.worlds.base.World` and :class:`~knitcap.worlds.base.Describable`: ``name`` is
  ``"robot"``; ``describe()`` gives the world and the driver's settings (JSON, stored with the
  session).
* It is no :class:`~knitcap.worlds.base.SuccessOracle` (success is a person's verdict, not a
  region of the policy space), so a session's ``auto`` stop rule is the paper's majority rule:
  learning stops when more than half of one generation's rollouts were successful or perfect.
* It is no :class:`~knitcap.worlds.base.BatchWorld`: one robot executes one rollout at a time.
* ``rollout()`` is not how a robot session advances: a rollout needs a person to place the cap, to
  press STOP and to label it, so it is run and labelled through the operator's console
  (:mod:`knitcap.console`), which drives the session's step API (``next_candidates`` /
  ``report``). Calling it raises :class:`~knitcap.errors.KnitcapError`.
"""

from __future__ import annotations

from typing import Any

from knitcap.errors import KnitcapError
from knitcap.outcome import Outcome
from knitcap.policy.spline import Policy
from knitcap.worlds.robot.driver import RobotDriver

ROBOT_WORLD = "robot"
"""The world name of sessions run on the robot (the store's ``sessions.world``)."""


class RobotWorld:
    """The robot behind ``driver`` as a world (module docstring)."""

    name = ROBOT_WORLD

    def __init__(self, driver: RobotDriver) -> None:
        self.driver = driver

    def describe(self) -> dict[str, Any]:
        """The world and the driver's settings (JSON), stored with a session."""
        return {"world": self.name, **self.driver.describe()}

    def rollout(self, policy: Policy, *, seed: int | None = None) -> Outcome:
        """Refused: a robot rollout is run, stopped and labelled through the console (§VII-C)."""
        raise KnitcapError(
            "a robot session is rolled out and labelled through the operator's console "
            "(knitcap console), not by RobotWorld.rollout"
        )
