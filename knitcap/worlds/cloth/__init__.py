"""The cloth world: a knit cap put on a head in a MuJoCo 4 simulation (see :mod:`.world`).

Modules: :mod:`.params` (ClothParams, Randomization), :mod:`.head` (the head collider),
:mod:`.model` (the MJCF), :mod:`.sim` (one simulation and its phases), :mod:`.metrics` (on the
head? perfect?), :mod:`.world` (ClothWorld, the contract), :mod:`.env` (gymnasium),
:mod:`.render` (clips), :mod:`.outcome_map` (the constant-phi sweep). MuJoCo is imported only when
a simulation is built.
"""

from __future__ import annotations
