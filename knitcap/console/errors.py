"""The console's errors, each an HTTP status of the API (paper §VII-C).

* :class:`~knitcap.errors.KnitcapError`: bad input the request schema cannot state (a head that is
  not a rotation, lambda_pre below lambda, ...): 400;
* :class:`NotFound`: a session, rollout, evaluation or trial that does not exist, or an id out of
  range: 404;
* :class:`ConsoleConflict`: a request that contradicts the state (another rollout is moving, a
  different label, STOP of a rollout that is not moving): 409; a
  :class:`~knitcap.errors.StoreError` (a damaged store) is answered with 409 too.
"""

from __future__ import annotations

from knitcap.errors import KnitcapError


class ConsoleConflict(KnitcapError):
    """A request that contradicts the state (another job is moving, a different label, ...)."""


class NotFound(KnitcapError):
    """A session, rollout, evaluation or trial that does not exist."""
