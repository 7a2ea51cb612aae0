"""What both failure-structure models keep of a session: its real rollouts, in order.

A model's whole state is the list of rollouts it was given (controls, label, theta_fail, f); its
rules are recomputed from them. :class:`RolloutRecords` gives both models
(:class:`~knitcap.learn.surrogates.failure_model.FailureModel`, issue 9's rules, and
:class:`~knitcap.learn.surrogates.failure_evidence.EvidenceModel`, the delay attribution) the
same explicit state: :meth:`records` to store, :meth:`replay` to rebuild after a resume.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from knitcap.errors import KnitcapError

FAILED, SUCCESSFUL, PERFECT = 0, 1, 2
"""The label codes the models store (``Outcome`` labels failed / successful / perfect)."""


class RolloutRecords:
    """A mixin for a model with ``x``, ``label``, ``theta_fail``, ``f`` lists, ``n``, ``size`` and
    ``add(x, label, theta_fail, f)``."""

    x: list[Any]
    label: list[int]
    theta_fail: list[float]
    f: list[float]
    n: int

    def records(self) -> dict[str, Any]:
        """The rollouts the model was given, in order (its whole state)."""
        return {
            "x": np.stack(self.x) if self.x else np.zeros((0, self.n)),
            "label": np.asarray(self.label, dtype=np.int8),
            "theta_fail": np.asarray(self.theta_fail, dtype=float),
            "f": np.asarray(self.f, dtype=float),
        }

    def replay(self, records: dict[str, Any]) -> None:
        """Add the rollouts of :meth:`records` again, in order (the model must be empty)."""
        if self.size:
            raise KnitcapError("replay needs an empty failure model")
        for x, code, tf, f in zip(
            records["x"], records["label"], records["theta_fail"], records["f"], strict=True
        ):
            self.add(x, int(code), None if int(code) != FAILED else float(tf), float(f))
