"""Run the CLI corpus (tests/cli_corpus_tables.py) and print the table of issue 12: per command,
the cases tried, clean errors, tracebacks, internal errors, wrong exit codes, inputs modified,
files created, hung and accepted (got into real work); with ``--failures``, every failing case.

    .venv/bin/python scripts/cli_corpus_table.py [--jobs 3] [--failures] [--match TEXT] [--json FILE]
                                                [--write-known]

``--write-known`` rewrites tests/cli_corpus_known.py: the failing rows, each with the file that owns
its command (tests/test_cli_corpus.py makes them strict xfails).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))

from cli_corpus_harness import run_cases, table  # noqa: E402
from cli_corpus_tables import all_cases  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--jobs", type=int, default=3, help="cases run at once (default 3)")
    parser.add_argument("--failures", action="store_true", help="list every failing case")
    parser.add_argument("--match", default="", help="only the cases whose id contains TEXT")
    parser.add_argument("--json", type=Path, help="also write every result as JSON")
    parser.add_argument("--write-known", action="store_true", help="rewrite tests/cli_corpus_known.py")
    args = parser.parse_args()
    cases = [c for c in all_cases() if args.match in c.id]
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="knitcap-corpus-") as d:
        results = run_cases(cases, Path(d), jobs=args.jobs)
    wall = time.monotonic() - t0
    cpu = sum(r.cpu for r in results.values())
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(table(results))
    print(
        f"\n{len(results)} cases in {wall:.1f} s wall; {cpu:.1f} s CPU in the cases "
        f"({ru.ru_utime + ru.ru_stime:.1f} s CPU in all child processes, fixtures included)"
    )
    if args.failures:
        for r in results.values():
            if r.problems():
                print("FAIL", r.summary())
    if args.json:
        args.json.write_text(
            json.dumps(
                [
                    {
                        "id": r.case.id,
                        "argv": list(r.case.argv),
                        "rc": r.rc,
                        "problems": r.problems(),
                        "stderr": r.stderr[-2000:],
                        "wall": r.wall,
                        "cpu": r.cpu,
                    }
                    for r in results.values()
                ],
                indent=1,
            )
        )
    if args.write_known:
        write_known({r.case.id: r.case.command for r in results.values() if r.problems()})
    return 0


OWNERS = {
    "trajectory": "knitcap/cli/policy_cmd.py",
    "render-depth": "knitcap/cli/head_cmd.py",
    "fit-head": "knitcap/cli/head_cmd.py",
    "study head-fit": "knitcap/cli/head_cmd.py",
    "learn": "knitcap/cli/learn_cmd.py",
    "rollout": "knitcap/cli/world_cmd.py",
    "study hyperparams": "knitcap/cli/study_cmd.py",
    "study toy-surrogates": "knitcap/cli/study_cmd.py",
    "console": "knitcap/cli/console_cmd.py",
    "demo": "knitcap/cli/demo_cmd.py",
}


def write_known(failing: dict[str, str]) -> None:
    """Rewrite tests/cli_corpus_known.py with the failing rows of commands owned by others."""
    path = TESTS / "cli_corpus_known.py"
    text = path.read_text()
    head = text[: text.index("KNOWN_FAILURES")]
    lines = [head + "KNOWN_FAILURES: dict[str, str] = {"]
    for cid in sorted(failing, key=lambda c: (failing[c], c)):
        owner = OWNERS.get(failing[cid])
        if owner is None:
            print(f"not marked (a command of the corpus' owner): {cid}", file=sys.stderr)
            continue
        lines.append(f"    {json.dumps(cid)}: {json.dumps(owner)},")  # ruff format's quotes
    lines.append("}")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path} ({len(lines) - 2} rows)")


if __name__ == "__main__":
    sys.exit(main())
