"""The cloth world: a knit cap put on a head in a MuJoCo 4 simulation (the contract: :mod:`.world`).

Modules: :mod:`.params` (ClothParams), :mod:`.variability` (what varies per rollout, with sources),
:mod:`.head` and :mod:`.heads` (the head collider, the default and scaled heads), :mod:`.model`
(the MJCF), :mod:`.sim` (one simulation and its phases), :mod:`.metrics` (on the head? perfect?),
:mod:`.world` (ClothWorld and its worker processes), :mod:`.env` (gymnasium),
:mod:`.render` (clips), :mod:`.uncover` (the eye-uncovering motion of §VIII). The studies are in
:mod:`knitcap.studies.cloth`. MuJoCo is imported only when a simulation is built.
"""

from __future__ import annotations
