"""DuckDB over the dataset's tables: one view per table, and the queries in ``sql/``.

Views read the compacted layer (pipeline.formats.compact: the segment files of the committed
version, named one by one, no glob); ``layer="staging"`` reads the per-trace partitions instead
(checks and benchmarks). Both give the same columns: the declared ones, ``trace``, and the
TIMESTAMP twins ``*_utc`` of the ``*_ns`` columns. Every table gets a view, also when it has no
rows yet: then an empty relation of that schema, so that a query over a young dataset returns no
rows instead of failing on a missing table. Paths reach DuckDB as bound parameters, never
formatted into SQL text; the session time zone is UTC, so timestamps print the same everywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import duckdb
import polars as pl

from pipeline.core import paths, tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact
from pipeline.model.costs import leaf_schema

PARTITIONED = compact.TABLES
LAYERS = ("compacted", "staging")
STAGING = ("stg_traversals", "trace_health")  # views over the tables, one sql/<name>.sql each

_FILES_SQL = "select * from read_parquet($files)"
# hive_types pins the partition column to text: DuckDB would otherwise cast trace=0042 to 42.
_HIVE_SQL = (
    "select {columns} from read_parquet($glob, hive_partitioning = true, "
    "hive_types = {{'trace': varchar}})"
)
_FILE_SQL = "select * from read_parquet($file)"


def connect(dp: DataPaths, layer: str = "compacted") -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB with a view per table of ``dp`` (and ``costs`` for the cost lookup)."""
    if layer not in LAYERS:
        raise ValueError(f"layer {layer!r}: expected one of {LAYERS}")
    con = duckdb.connect(":memory:")
    con.execute("set TimeZone = 'UTC'")
    version = compact.read_version(dp) if layer == "compacted" else None
    for table in PARTITIONED:
        if layer == "compacted":
            files = compact.table_files(dp, table, version) if version is not None else []
            _files_view(con, table, files)
        else:
            _staging_view(con, table, getattr(dp, table))
    _costs_view(con, dp.costs)
    for name in STAGING:
        con.sql(sql_text(name)).create_view(name)
    return con


def _files_view(con: duckdb.DuckDBPyConnection, table: str, files: list[Path]) -> None:
    if files:
        con.sql(_FILES_SQL, params={"files": [str(f) for f in files]}).create_view(table)
    else:
        con.from_arrow(compact.segment_schema(table).empty_table()).create_view(table)


def _staging_view(con: duckdb.DuckDBPyConnection, table: str, folder: Path) -> None:
    if not any(folder.glob(f"trace=*/{tables.PART}")):
        con.from_arrow(compact.segment_schema(table).empty_table()).create_view(table)
        return
    columns = ", ".join(
        [f'"{c}"' for c in (*tables.schema(table).names, "trace")]
        + [
            f'make_timestamp_ns("{ns}")::timestamptz_ns as "{utc}"'
            for ns, utc in compact.utc_columns(table).items()
        ]
    )
    glob = str(folder / "trace=*" / tables.PART)
    con.sql(_HIVE_SQL.format(columns=columns), params={"glob": glob}).create_view(table)


def _costs_view(con: duckdb.DuckDBPyConnection, file: Path) -> None:
    if file.is_file():
        con.sql(_FILE_SQL, params={"file": str(file)}).create_view("costs")
    else:
        con.from_arrow(leaf_schema().empty_table()).create_view("costs")


def sql_text(name: str) -> str:
    """The text of ``sql/<name>.sql``."""
    return (paths.SQL / f"{name}.sql").read_text()


def query(dp: DataPaths, name: str, **params: Any) -> pl.DataFrame:
    """Run ``sql/<name>.sql`` over the dataset's views with ``params`` bound as ``$name``."""
    con = connect(dp)
    try:
        out: pl.DataFrame = con.sql(sql_text(name), params=params).pl()
        return out
    finally:
        con.close()
