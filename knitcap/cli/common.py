"""Helpers the command modules share: the rich console, opening a session store, status lines."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError


def console() -> Any:
    """A rich console; wide when the output is not a terminal, so tables are not cut."""
    from rich.console import Console

    c = Console()
    return c if c.is_terminal else Console(width=200)


def open_store(db: Path, *, create: bool, readonly: bool = False) -> Any:
    """The session store ``--db`` names. ``create``: make it if missing; ``readonly``: only read
    it (works on read-only files and folders and never changes a byte, side files included)."""
    from knitcap.store import Store

    if not create and not db.exists():
        raise KnitcapError(f"no session store at {db} (--db); check the path")
    return Store(db, create=create, readonly=readonly)


def read_head(path: Path, option: str) -> Any:
    """The head model of ``option``: a regular, readable ``knitcap.head/1`` file (a FIFO or a
    folder is refused before anything reads it), or a one-line error naming the option and file."""
    from knitcap.fileio import input_file
    from knitcap.head.model import load_head

    input_file(path, option=option, what="head file")
    try:
        return load_head(path)
    except KnitcapError as exc:
        raise KnitcapError(f"{option} {path}: {exc}") from None


def status(message: str, *targets: Any) -> None:
    """A status line ("wrote ..."): on stdout, or on stderr when an output goes to stdout."""
    to_stderr = any(getattr(t, "is_stdout", False) for t in targets)
    print(message, file=sys.stderr if to_stderr else sys.stdout)
