"""The project's error types.

Every error a user can cause by bad input (a NaN cloud, a malformed file, an impossible
parameter) is a :class:`KnitcapError`. The command line prints its message as one line on
stderr and exits with code 2; library users catch it like any ``ValueError``.
"""


class KnitcapError(ValueError):
    """Bad input or an impossible parameter; the message is one line meant for the user."""


class StoreError(KnitcapError):
    """A session database that is corrupt, foreign or newer than this code."""


class Interrupted(Exception):
    """Ctrl-C, with what the user should know (``raise Interrupted("... resume with ...") from
    None`` in an ``except KeyboardInterrupt``): the command line prints ``knitcap: interrupted:
    MESSAGE`` as its one line and exits with code 130. (typer swallows a KeyboardInterrupt's
    message; this is not a KeyboardInterrupt, so it reaches the error path whole.)"""
