"""The project's error types.

Every error a user can cause by bad input (a NaN cloud, a malformed file, an impossible
parameter) is a :class:`KnitcapError`. The command line prints its message as one line on
stderr and exits with code 2; library users catch it like any ``ValueError``.
"""


class KnitcapError(ValueError):
    """Bad input or an impossible parameter; the message is one line meant for the user."""


class StoreError(KnitcapError):
    """A session database that is corrupt, foreign or newer than this code."""
