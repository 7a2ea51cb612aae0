"""The options of the head fit's unseen back that ``fit-head`` and ``study head-fit`` share (one
definition, so that their names, defaults and help stay the same in both)."""

from __future__ import annotations

from typing import Any

import typer


def outline_weight_option() -> Any:
    return typer.Option(
        None,
        "--outline-weight",
        help="With --back outline: the weight of the outline's mean squared gap (default 0.125).",
    )


def no_triaxial_option() -> Any:
    return typer.Option(
        False,
        "--no-triaxial",
        help="With --back outline: refine the spheroid (b = c) directly (default: the head's length "
        "and height apart, then the spheroid nearest that surface above the nose + 3 cm).",
    )


def rim_incidence_option() -> Any:
    return typer.Option(
        None,
        "--rim-incidence",
        help="With --back outline: the incidence (degrees, 45-90) at which the sensor's outline "
        "meets the head (default: measured on the frame; 90: the outline's rays graze the head).",
    )
