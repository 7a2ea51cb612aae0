"""Export a stored session's rollouts, one row a rollout (CSV, JSON or Parquet)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from knitcap.errors import KnitcapError
from knitcap.fileio import Format, output_target

EXPORT_FORMATS = (
    Format("csv", (".csv",)),
    Format("json", (".json",)),
    Format("parquet", (".parquet", ".pq"), binary=True),
)
FORMATS = tuple(f.name for f in EXPORT_FORMATS)


def rollout_rows(store: Any, session_id: int) -> list[dict[str, Any]]:
    """The session's rollouts as flat rows (see :meth:`knitcap.store.RolloutRecord.to_row`)."""
    return [r.to_row() for r in store.rollouts(session_id)]


def rollouts_bytes(store: Any, session_id: int, fmt: str) -> tuple[bytes, int]:
    """The rollouts of ``session_id`` encoded in ``fmt`` and their number."""
    if fmt not in FORMATS:
        raise KnitcapError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    rows = rollout_rows(store, session_id)
    columns = list(rows[0]) if rows else ["session", "rollout"]
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return buf.getvalue().encode("utf-8"), len(rows)
    if fmt == "json":
        doc = {"schema": "knitcap.rollouts/1", "session": session_id, "rollouts": rows}
        return (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8"), len(rows)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise KnitcapError("Parquet export needs pyarrow: pip install 'knitcap[study]'") from None
    table = pa.Table.from_pylist(rows) if rows else pa.table({c: [] for c in columns})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes(), len(rows)


def export_rollouts(store: Any, session_id: int, out: str | Path, fmt: str | None = None) -> int:
    """Write the rollouts of ``session_id`` to ``out`` (atomically; never over the store) in
    ``fmt`` (default: from the suffix, CSV without one); returns the number of rows."""
    target = output_target(
        out, formats=EXPORT_FORMATS, fmt=fmt, default="csv", inputs={"store": _store_files(store)}
    )
    data, n = rollouts_bytes(store, session_id, target.format)
    target.write_bytes(data)
    return n


def _store_files(store: Any) -> list[Path]:
    from knitcap.fileio import store_files

    path = getattr(store, "path", None)
    return store_files(path) if path is not None else []
