"""Export a stored session's rollouts, one row a rollout (CSV, JSON or Parquet)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.fileio import write_bytes_atomic

FORMATS = ("csv", "json", "parquet")


def rollout_rows(store: Any, session_id: int) -> list[dict[str, Any]]:
    """The session's rollouts as flat rows (see :meth:`knitcap.store.RolloutRecord.to_row`)."""
    return [r.to_row() for r in store.rollouts(session_id)]


def export_rollouts(store: Any, session_id: int, out: str | Path, fmt: str = "csv") -> int:
    """Write the rollouts of ``session_id`` to ``out`` in ``fmt``; returns the number of rows."""
    if fmt not in FORMATS:
        raise KnitcapError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    rows = rollout_rows(store, session_id)
    columns = list(rows[0]) if rows else ["session", "rollout"]
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        write_bytes_atomic(buf.getvalue().encode("utf-8"), out)
    elif fmt == "json":
        text = json.dumps({"schema": "knitcap.rollouts/1", "session": session_id, "rollouts": rows}, indent=1)
        write_bytes_atomic((text + "\n").encode("utf-8"), out)
    else:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise KnitcapError("Parquet export needs pyarrow: pip install 'knitcap[study]'") from None
        table = pa.Table.from_pylist(rows) if rows else pa.table({c: [] for c in columns})
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        write_bytes_atomic(sink.getvalue().to_pybytes(), out)
    return len(rows)
