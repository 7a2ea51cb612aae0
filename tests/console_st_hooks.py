"""schemathesis hooks for tests/test_console_schemathesis.py (loaded through SCHEMATHESIS_HOOKS).

``POST /api/sessions`` may refuse a body that is valid by its schema with 400 only for what JSON
Schema cannot state (knitcap.console.schema): a head whose rotation is not a rotation or whose
size is not a human head's, lambda_pre or the failure learner's pool below lambda, x0_low above
x0_high. This check fails on any other 400 there, and on a 400 anywhere else.
"""

from __future__ import annotations

import re

import schemathesis

CROSS_FIELD = re.compile(
    r"rotation|semi-axes|human head|ellipsoid|nose_tip|symmetry_plane"
    r"|lambda_pre \(\d+\) must be at least lambda|pool \(\d+\) must be at least lambda|x0 range",
)


@schemathesis.check
def only_documented_400(ctx, response, case):  # type: ignore[no-untyped-def]
    """A 400 is for bad input the schema cannot state, on POST /api/sessions only."""
    if response.status_code != 400:
        return None
    detail = response.json().get("detail", "")
    if case.operation.path == "/api/sessions" and case.method.upper() == "POST":
        if isinstance(detail, str) and CROSS_FIELD.search(detail):
            return None
    raise AssertionError(f"400 that is not a documented cross-field rule: {detail!r}")
