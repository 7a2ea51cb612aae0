"""Worlds to learn in: one file (or folder) a world, all behind :class:`~knitcap.worlds.base.World`.

``WORLDS`` maps a world's command-line name to the import path of its class, imported lazily so
that the toy world does not pull in MuJoCo.
"""

from __future__ import annotations

from typing import Any

from knitcap.lazy import load_entry

WORLDS: dict[str, str] = {
    "toy": "knitcap.worlds.toy:ToyWorld",
    "cloth": "knitcap.worlds.cloth.world:ClothWorld",
}


def world_class(name: str) -> Any:
    """The class of the world called ``name``."""
    return load_entry(WORLDS, name, "world")
