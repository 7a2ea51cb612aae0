"""How long a path takes (kept apart from the trajectory maths so the CLI can read it cheaply)."""

from __future__ import annotations

#: The default duration of a path (s) that a robot executes (``knitcap trajectory``, the console):
#: slow, about 3 cm/s along a 30 cm path, as a first run on a real head should be. The cloth world
#: simulates a faster pull (``ClothParams.path_duration`` = 2.5 s): its outcome map and benchmark are
#: calibrated there and a simulated second costs CPU. A policy phi(theta) does not depend on the
#: speed; the speed is a property of the world that executes it.
DEFAULT_DURATION_S = 10.0
