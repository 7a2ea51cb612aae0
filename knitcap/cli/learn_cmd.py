"""Commands of this group register on knitcap.cli.app.app when imported."""

from __future__ import annotations
