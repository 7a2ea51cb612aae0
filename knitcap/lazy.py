"""Lazy imports by name: a registry maps a command-line name to "module:attribute", imported only
when that entry is used (so the toy world does not pull in MuJoCo, nor the CLI the console)."""

from __future__ import annotations

import importlib
from typing import Any

from knitcap.errors import KnitcapError


def load_entry(registry: dict[str, str], name: str, kind: str) -> Any:
    """The object ``registry[name]`` names; a clear error for an unknown ``name``."""
    try:
        target = registry[name]
    except KeyError:
        raise KnitcapError(f"unknown {kind} {name!r}; choose one of {', '.join(registry)}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)
