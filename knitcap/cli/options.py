"""Parsers for command-line values shared by several commands."""

from __future__ import annotations

import math

from knitcap.errors import KnitcapError


def parse_floats(text: str, name: str, count: int | None = None) -> list[float]:
    """'0.9,0.8,...' to floats; a clear error for anything else (NaN included)."""
    try:
        values = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise KnitcapError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise KnitcapError(f"{name} is empty")
    if any(not math.isfinite(v) for v in values):
        raise KnitcapError(f"{name} must be finite numbers, got {text!r}")
    if count is not None and len(values) != count:
        raise KnitcapError(f"{name} needs {count} numbers, got {len(values)}")
    return values
