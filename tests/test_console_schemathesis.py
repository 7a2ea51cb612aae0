"""schemathesis against a live console: no 5xx, no schema mismatch (issue 12, paper §VII-C).

``st run`` (schemathesis, pinned in pyproject's dev extra) generates requests for every operation
of ``/openapi.json`` (its examples, coverage and fuzzing phases; bounded by ``--max-examples`` and
a fixed seed) against ``knitcap console`` in a subprocess on 127.0.0.1 (uvicorn; the sim driver on
the toy world), with a session open so that rollout ids name real rollouts. Every check is on:
no server error, status codes, media types, headers and bodies as documented, schema-valid data
accepted, invalid data rejected, 405 with ``Allow``. ``POST /api/sessions`` may answer 400 for
a schema-valid body, but only for the rules JSON Schema cannot state (tests/console_st_hooks.py).
The numbers (cases generated, failures) and the console's status codes are printed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from console_live import LiveConsole

HERE = Path(__file__).resolve().parent
MAX_EXAMPLES = 10
SEED = 12
CONFIG = """
[[operations]]
include-path-regex = "^/api/sessions$"
checks.positive_data_acceptance.expected-statuses = ["2xx", "400", "409"]
"""


def test_schemathesis_finds_no_server_error_and_no_mismatch(tmp_path: Path) -> None:
    st = Path(sys.executable).with_name("st")
    assert st.exists() or shutil.which("st"), "schemathesis is not installed (pip install -e '.[dev]')"
    con = LiveConsole(tmp_path / "s.sqlite", speed=50.0, duration=1.0)
    try:
        assert con.client.post("/api/sessions", json={"seed": 1}).status_code == 200
        (tmp_path / "st.toml").write_text(CONFIG)
        env = {
            **os.environ,
            "SCHEMATHESIS_HOOKS": "console_st_hooks",
            "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
        }
        cmd = [
            str(st if st.exists() else shutil.which("st")),
            "--config-file",
            str(tmp_path / "st.toml"),
            "run",
            f"{con.url}/openapi.json",
            "--header",
            "X-Knitcap-Request: 1",
            "--max-examples",
            str(MAX_EXAMPLES),
            "--seed",
            str(SEED),
            "--workers",
            "1",
            "--report",
            "json",
            "--report-json-path",
            str(tmp_path / "report.json"),
        ]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=170, cwd=tmp_path, env=env)
        report = json.loads((tmp_path / "report.json").read_text())
        cases = report["test_cases"]
        statuses = dict(sorted(con.status_counts().items()))
        print(
            f"\nschemathesis {report['schemathesis_version']}: {report['operations']['tested']} operations, "
            f"{cases['generated']} cases generated, {cases['with_failures']} with failures, "
            f"{len(report['errors'])} errors, {report['running_time']:.1f} s; "
            f"console status codes: {statuses}"
        )
        assert r.returncode == 0, r.stdout[-6000:]
        assert cases["with_failures"] == 0 and not report["failures"] and not report["errors"]
        assert report["operations"]["tested"] == report["operations"]["total"] >= 20
        assert cases["generated"] >= 500
        assert not [s for s in statuses if s >= 500], statuses
        assert "Traceback" not in con.log.read_text()
    finally:
        con.close()
