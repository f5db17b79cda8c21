"""DuckDB over the dataset's tables: one view per table, and the queries in ``sql/``.

Views read the compacted layer (pipeline.formats.compact: the segment files of the committed
version, named one by one, no glob); ``layer="staging"`` reads the per-trace partitions instead
(checks and benchmarks). Both give the same columns: the declared ones, ``trace``, and the
TIMESTAMP twins ``*_utc`` of the ``*_ns`` columns. Every table gets a view, also when it has no
rows yet: then an empty relation of that schema, so that a query over a young dataset returns no
rows instead of failing on a missing table. Paths reach DuckDB as bound parameters, never
formatted into SQL text; the session time zone is UTC, so timestamps print the same everywhere.
Opening the compacted layer's views reads JSON and Parquet footers only (no Arrow or Polars in
this process unless a table is empty or a query result is asked for as a frame).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import duckdb

from pipeline.core import paths
from pipeline.core.errors import LookupFileError
from pipeline.core.paths import DataPaths
from pipeline.formats import versions

if TYPE_CHECKING:
    import polars as pl

PARTITIONED = versions.TABLES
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
    version = versions.read_version(dp) if layer == "compacted" else None
    for table in PARTITIONED:
        if layer == "compacted":
            files = versions.table_files(dp, table, version) if version is not None else []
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
        _empty_view(con, table)


# DuckDB's names of the declared column types (pipeline.core.tables has their Arrow types)
_DUCKDB_TYPES = {
    "bool": "boolean",
    "int8": "tinyint",
    "int16": "smallint",
    "int32": "integer",
    "int64": "bigint",
    "float32": "float",
    "float64": "double",
    "string": "varchar",
    "list<int32>": "integer[]",
    "list<string>": "varchar[]",
}


def _empty_view(con: duckdb.DuckDBPyConnection, table: str, segment: bool = True) -> None:
    """A view of no rows with the columns of a compacted segment
    (pipeline.formats.compact.segment_schema), or with ``segment=False`` the declared columns
    alone, made without Arrow."""
    declared = _declared_columns(table)
    cols = [f'null::{_DUCKDB_TYPES[t]} as "{c}"' for c, t in declared]
    if segment:
        cols.append('null::varchar as "trace"')
        cols += [  # the TIMESTAMP twins of the int64 *_ns columns (compact.utc_columns)
            f'null::timestamptz_ns as "{c.removesuffix("_ns")}_utc"'
            for c, t in declared
            if c.endswith("_ns") and t == "int64"
        ]
    con.sql(f"select {', '.join(cols)} where false").create_view(table)


def _staging_view(con: duckdb.DuckDBPyConnection, table: str, folder: Path) -> None:
    from pipeline.core import tables
    from pipeline.formats import compact

    if not any(folder.glob(f"trace=*/{tables.PART}")):
        _empty_view(con, table)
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


@cache
def _declared_columns(table: str) -> tuple[tuple[str, str], ...]:
    """(name, type) of the columns of ``schemas/parquet/<table>.json`` (the Arrow schema is
    pipeline.core.tables.schema)."""
    doc = json.loads((paths.SCHEMAS / "parquet" / f"{table}.json").read_text())
    return tuple((c["name"], c["type"]) for c in doc["columns"])


def _open_lookup(
    con: duckdb.DuckDBPyConnection, file: Path
) -> tuple[duckdb.DuckDBPyRelation | None, str]:
    """The cost lookup ``file`` as a relation, or None and why it cannot be read (one line)."""
    try:
        rel = con.sql(_FILE_SQL, params={"file": str(file)})
    except duckdb.Error as exc:
        return None, f"not a readable Parquet cost lookup ({' '.join(str(exc).split())})"
    if tuple(rel.columns) != tuple(c for c, _ in _declared_columns("costs")):
        return None, "columns differ from the declared costs leaf table"
    return rel, ""


def lookup_fault(file: Path) -> str | None:
    """Why the cost lookup ``file`` cannot be read, in one line; None when it can, or when
    there is none."""
    if not file.is_file():
        return None
    con = duckdb.connect(":memory:")
    try:
        rel, fault = _open_lookup(con, file)
    finally:
        con.close()
    return None if rel is not None else fault


def _costs_view(con: duckdb.DuckDBPyConnection, file: Path) -> None:
    if not file.is_file():
        _empty_view(con, "costs", segment=False)
        return
    rel, fault = _open_lookup(con, file)
    if rel is None:
        raise LookupFileError(f"{file}: {fault}; `sitcost train` writes it again")
    rel.create_view("costs")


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
