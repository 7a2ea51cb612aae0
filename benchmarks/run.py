"""Run the benchmarks: every ``benchmarks/bench_*.py`` exposes ``run() -> dict``.

    .venv/bin/python benchmarks/run.py --out benchmarks/results [--only NAME ...]

Each result is written to ``OUT/NAME.json`` together with the machine it ran on; speed and memory
targets are checked here, never in the unit tests.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def machine() -> dict[str, object]:
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "results")
    parser.add_argument("--only", nargs="*", default=None, help="benchmark names (bench_NAME.py)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    failed = []
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if args.only and name not in args.only:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        assert spec.loader is not None
        spec.loader.exec_module(module)
        print(f"[bench] {name} ...", flush=True)
        start = time.perf_counter()
        result = module.run()
        result = {
            "benchmark": name,
            "wall_s": round(time.perf_counter() - start, 3),
            "machine": machine(),
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            **result,
        }
        (args.out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
        ok = result.get("target_met", True)
        print(
            f"[bench] {name}: {json.dumps({k: v for k, v in result.items() if k != 'machine'})}", flush=True
        )
        if not ok:
            failed.append(name)
    if failed:
        print(f"[bench] targets missed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
