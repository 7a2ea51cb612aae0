"""Shared fixtures. The real head scan lives in ../shared/data/heads/ (never in this repo): a test
that needs it skips on a user's clone without it, and fails in CI (KNITCAP_REQUIRE_SCAN=1)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCAN = REPO.parent / "shared" / "data" / "heads" / "LeePerrySmith.glb"


@pytest.fixture(scope="session")
def head_scan_path() -> Path:
    """Path of the real head scan; skips (or fails under CI) when it is missing."""
    if not SCAN.exists():
        message = f"the real head scan is not at {SCAN} (it is not shipped with the project)"
        if os.environ.get("KNITCAP_REQUIRE_SCAN"):
            pytest.fail(message)
        pytest.skip(message)
    return SCAN
