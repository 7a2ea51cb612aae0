"""The real robot as a world (paper §VII-C): the driver protocol, the drivers and the operator's labels.

* :mod:`~knitcap.worlds.robot.driver`: :class:`RobotDriver` (prepare, execute with progress, stop,
  status) and its value types;
* :mod:`~knitcap.worlds.robot.sim`: the cloth world (or any world) as a stand-in robot;
* :mod:`~knitcap.worlds.robot.ros`: roslibpy over rosbridge (ROS 1 or 2);
* :mod:`~knitcap.worlds.robot.command`: a user's program per rollout;
* :mod:`~knitcap.worlds.robot.labels`: failed / successful / perfect and the STOP theta to an Outcome;
* :mod:`~knitcap.worlds.robot.world`: :class:`RobotWorld`, the robot as a world (its contract).

The drivers are imported lazily (``DRIVERS`` names their classes) so that the sim driver does not
pull in roslibpy, nor the ros driver MuJoCo.
"""

from __future__ import annotations

from typing import Any

from knitcap.lazy import load_entry

DRIVERS: dict[str, str] = {
    "sim": "knitcap.worlds.robot.sim:SimDriver",
    "ros": "knitcap.worlds.robot.ros:RosDriver",
    "command": "knitcap.worlds.robot.command:CommandDriver",
}


def driver_class(name: str) -> Any:
    """The class of the driver called ``name``."""
    return load_entry(DRIVERS, name, "robot driver")
