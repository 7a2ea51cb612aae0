"""The bounds of the console's numbers that are not session parameters, each defined once.

Session parameters are checked by :mod:`knitcap.learn.config`; these, through :mod:`knitcap.checks`:

* ids (sessions, rollouts, evaluations): an SQLite integer in [0, :data:`ID_MAX`]; anything else
  names nothing, hence :class:`~knitcap.console.errors.NotFound` (404);
* a rollout's trajectory: its duration in (0, :data:`DURATION_MAX`] s and its number of poses in
  [2, :data:`SAMPLES_MAX`];
* the trials of an evaluation: :data:`knitcap.console.evaluation.TRIALS_MAX`.
"""

from __future__ import annotations

from typing import Any

from knitcap.checks import check_int, check_positive
from knitcap.console.errors import NotFound
from knitcap.errors import KnitcapError
from knitcap.store import MAX_ID

ID_MAX = MAX_ID
"""The largest id of the store (the largest SQLite integer)."""
DURATION_MAX = 600.0
"""The longest trajectory of a rollout, seconds (the paper's take about 10 s)."""
SAMPLES_MAX = 100_000
"""The most poses of a rollout's trajectory."""


def check_id(what: str, value: Any, high: int = ID_MAX) -> int:
    """``value`` as an id of ``what`` in [0, high]; anything else is :class:`NotFound`."""
    try:
        return check_int(what, value, 0, high)
    except KnitcapError:
        raise NotFound(f"no {what} {value!r}: an id is an integer in [0, {high}]") from None


def check_duration(value: Any, name: str = "duration") -> float:
    """A trajectory's duration in seconds, in (0, :data:`DURATION_MAX`]."""
    return check_positive(name, value, DURATION_MAX)


def check_samples(value: Any, name: str = "samples") -> int:
    """A trajectory's number of poses, in [2, :data:`SAMPLES_MAX`]."""
    return check_int(name, value, 2, SAMPLES_MAX)
