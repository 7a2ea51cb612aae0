"""Running a test's subprocess where file permissions bind: as root (who writes anywhere) through
``setpriv`` without the capabilities that bypass them (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH,
CAP_FOWNER); as any other user, as is."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

DROP_CAPS = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner,-linux_immutable"]


def prefix() -> list[str]:
    """The command prefix; skips the test where permissions cannot be made to bind."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: read-only files cannot be tested here")
    if subprocess.run([*DROP_CAPS, "true"], capture_output=True).returncode != 0:
        pytest.skip("setpriv cannot drop capabilities here: read-only files cannot be tested")
    return DROP_CAPS
