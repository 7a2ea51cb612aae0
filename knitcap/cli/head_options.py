"""The options of the head fit (its unseen back, its budget) that ``fit-head`` and ``study
head-fit`` share (one definition, so that their names, defaults and help stay the same in both)."""

from __future__ import annotations

from typing import Any

import typer

from knitcap.head.fit_defaults import GENERATIONS, MAX_GENERATIONS

#: The largest generation count either option accepts (no typo passes it).
GENERATIONS_LIMIT = 1000


def generations_option() -> Any:
    return typer.Option(
        GENERATIONS,
        "--generations",
        help="Active-CMA-ES generations, at least (paper: 30); then on until converged, up to "
        "--max-generations.",
    )


def max_generations_option() -> Any:
    return typer.Option(
        None,
        "--max-generations",
        help="Go on after --generations until CMA-ES has converged, up to this many generations "
        f"(default: {MAX_GENERATIONS}, or --generations if more; equal to --generations: a fixed "
        "budget, the paper's).",
    )


def check_budget(generations: int, max_generations: int | None) -> tuple[int, int]:
    """The two generation counts, checked (a clear error for a bad one); without
    ``--max-generations``, the larger of :data:`MAX_GENERATIONS` and ``--generations``."""
    from knitcap.checks import check_int
    from knitcap.errors import KnitcapError

    generations = check_int("--generations", generations, 1, GENERATIONS_LIMIT)
    if max_generations is None:
        return generations, max(MAX_GENERATIONS, generations)
    max_generations = check_int("--max-generations", max_generations, 1, GENERATIONS_LIMIT)
    if max_generations < generations:
        raise KnitcapError(
            f"--max-generations ({max_generations}) must be at least --generations ({generations})"
        )
    return generations, max_generations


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
