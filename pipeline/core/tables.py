"""The Parquet tables: schemas declared once in ``schemas/parquet/``, checked on write and read.

The staging layer: every table Hive-partitioned by trace, ``<table>/trace=<id>/part-0.parquet``
(ids are safe partition values, pipeline.core.paths.safe_trace_id). The partition column lives
in the path, not in the file. Every write or removal of a partition marks its trace dirty
(``<root>/compact/dirty/<id>``, before and after the change), which is how the compacted layer
(pipeline.formats.compact) learns what to fold in without listing every partition.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from functools import cache
from pathlib import Path

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import paths
from pipeline.core.atomic import replacing
from pipeline.core.errors import SchemaError

_TYPES: dict[str, pa.DataType] = {
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int16": pa.int16(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "string": pa.string(),
    "list<int32>": pa.list_(pa.int32()),
    "list<string>": pa.list_(pa.string()),
}
PART = "part-0.parquet"


@cache
def schema(table: str) -> pa.Schema:
    """The declared Arrow schema of a table (without the partition column)."""
    doc = json.loads((paths.SCHEMAS / "parquet" / f"{table}.json").read_text())
    return pa.schema([pa.field(c["name"], _TYPES[c["type"]]) for c in doc["columns"]])


def schema_hash(*names: str) -> str:
    """A short fingerprint of the declared schemas of these tables."""
    text = "|".join(schema(n).to_string() for n in names)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def conform(table: str, df: pl.DataFrame) -> pa.Table:
    """The DataFrame as an Arrow table of the declared schema; SchemaError if it cannot be."""
    want = schema(table)
    if df.columns != want.names:
        raise SchemaError(
            f"table {table}: columns {df.columns} differ from the declared {want.names}"
        )
    try:
        return df.to_arrow().cast(want)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
        raise SchemaError(f"table {table}: cannot cast to the declared schema ({exc})") from exc


def partition_file(table_dir: Path, trace: str) -> Path:
    return table_dir / f"trace={trace}" / PART


def dirty_marker(table_dir: Path, trace: str) -> Path:
    """The marker saying a trace's staging partitions changed since the last compaction."""
    return table_dir.parent / "compact" / "dirty" / trace


def mark_dirty(table_dir: Path, trace: str) -> None:
    """Create the trace's dirty marker unless it exists (an empty file; O_EXCL, no rename)."""
    marker = dirty_marker(table_dir, trace)
    marker.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(FileExistsError):
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))


def write_partition(table: str, table_dir: Path, trace: str, df: pl.DataFrame) -> Path:
    """Write one trace's partition atomically (temporary file, then rename); returns its path.

    The trace is marked dirty before (a crash after the rename still leaves the mark) and after
    (a compaction that took the mark while this ran still sees the new file next time).
    """
    arrow = conform(table, df)
    out = partition_file(table_dir, trace)
    mark_dirty(table_dir, trace)
    with replacing(out) as tmp:
        pq.write_table(arrow, tmp, compression="zstd")
    mark_dirty(table_dir, trace)
    return out


def remove_partition(table_dir: Path, trace: str) -> None:
    """Remove a trace's partition (when the trace was rejected on a rerun)."""
    path = partition_file(table_dir, trace)
    if path.exists():
        mark_dirty(table_dir, trace)
        path.unlink(missing_ok=True)
        mark_dirty(table_dir, trace)


def read_partition(table: str, table_dir: Path, trace: str) -> pl.DataFrame:
    """Read one trace's partition, checking it against the declared schema."""
    path = partition_file(table_dir, trace)
    try:
        got = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SchemaError(f"{path}: cannot read Parquet ({exc})") from exc
    if not got.schema.equals(schema(table)):
        have = ", ".join(f"{f.name} {f.type}" for f in got.schema)  # one line, unlike to_string
        raise SchemaError(f"{path}: schema ({have}) differs from the declared {table}")
    out = pl.from_arrow(got)
    assert isinstance(out, pl.DataFrame)
    return out


def empty(table: str) -> pl.DataFrame:
    """An empty DataFrame of the table's schema."""
    out = pl.from_arrow(schema(table).empty_table())
    assert isinstance(out, pl.DataFrame)
    return out
