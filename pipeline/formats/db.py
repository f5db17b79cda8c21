"""DuckDB over the dataset's tables: one view per table, and the queries in ``sql/``.

Views read the compacted layer (pipeline.formats.compact: the segment files of the committed
version, named one by one, no glob); ``layer="staging"`` reads the per-trace partitions instead
(checks and benchmarks). Both give the same columns: the declared ones, ``trace``, and the
TIMESTAMP twins ``*_utc`` of the ``*_ns`` columns. Every table gets a view, also when it has no
rows yet: then an empty relation of that schema, so that a query over a young dataset returns no
rows instead of failing on a missing table. On an object-store root (a Store) the views read the
same objects by ``s3://`` URL through a registered fsspec filesystem (range reads, no download).
Paths and URLs reach DuckDB as bound parameters, never formatted into SQL text; the session time
zone is UTC, so timestamps print the same everywhere.
Opening the compacted layer's views reads JSON and Parquet footers only (no Arrow or Polars in
this process unless a table is empty or a query result is asked for as a frame).
"""

from __future__ import annotations

import json
import re
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import duckdb

from pipeline.core import paths
from pipeline.core.errors import LookupFileError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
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

Root: TypeAlias = DataPaths | Store  # a local data root's folders, or an object-store root
COSTS = "models/costs.parquet"  # the lookup's name under a root (DataPaths.costs)


# How long a reader trusts a changeable object's size and tag (DuckDB asks for them ~10 times
# per file it opens; each is a HEAD request without this memory). Compacted segments and leaf
# indexes are named by their content: never changed, they are remembered for the process.
INFO_SECONDS = 5.0
_IMMUTABLE = re.compile(r"/compact/(?:index|[a-z]+)/[0-9a-f]{32,64}\.(?:parquet|json)$")


@cache
def _remembering_fs() -> type:
    """An s3fs filesystem class that keeps the HEAD answers of objects (:data:`INFO_SECONDS`;
    a content-named segment for good)."""
    import time

    import s3fs

    class Remembering(s3fs.S3FileSystem):  # type: ignore[misc]
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(**kwargs)
            self._seen: dict[str, tuple[float, dict[str, Any]]] = {}

        async def _info(self, path: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
            # (path, bucket, key, refresh, version_id): bucket and key only repeat the path
            rest = dict(zip(("refresh", "version_id"), args[2:], strict=False)) | kwargs
            plain = not rest.get("refresh") and rest.get("version_id") is None
            key = self._strip_protocol(path)
            now = time.monotonic()
            hit = self._seen.get(key)
            if plain and hit is not None and (now - hit[0] < INFO_SECONDS or hit[0] < 0):
                return hit[1]
            got: dict[str, Any] = await super()._info(path, *args, **kwargs)
            if plain and got.get("type") == "file":
                self._seen[key] = (-1.0 if _IMMUTABLE.search(key) else now, got)
            return got

    return Remembering


@cache
def reading_fs(url: str) -> Any:
    """The filesystem this process reads the root at ``url`` through (the Store's settings: the
    endpoint from the environment, no listings cache), remembering its objects' sizes and tags
    (:func:`_remembering_fs`); one per root, so one root's memory never serves another."""
    return _remembering_fs()(use_listings_cache=False, skip_instance_cache=True)


def register(con: duckdb.DuckDBPyConnection, store: Store) -> None:
    """Let ``con`` read the store's ``s3://`` objects through a :func:`reading_fs`."""
    con.register_filesystem(reading_fs(store.url))


def read_version(root: Root) -> versions.Version | None:
    """The compacted layer's committed version (pipeline.formats.versions) of either root."""
    if isinstance(root, DataPaths):
        return versions.read_version(root)
    name = "compact/current.json"
    try:
        data = root.read_bytes(name)
    except FileNotFoundError:
        return None
    return versions.parse_version(data, root.url_of(name))


def pending(root: Root) -> int:
    """How many traces changed in staging since the last compaction (dirty marks)."""
    if isinstance(root, DataPaths):
        return versions.pending(root)
    return len(root.list("compact/dirty"))


def table_files(root: Root, table: str, version: versions.Version | None) -> list[str]:
    """The segment files (local paths or ``s3://`` URLs) of a table in ``version``."""
    names = [] if version is None else version.files(table)
    if isinstance(root, DataPaths):
        return [str(root.compact / f) for f in names]
    return [root.url_of(f"compact/{f}") for f in names]


def connect(dp: Root, layer: str = "compacted") -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB with a view per table of ``dp`` (and ``costs`` for the cost lookup)."""
    if layer not in LAYERS:
        raise ValueError(f"layer {layer!r}: expected one of {LAYERS}")
    con = duckdb.connect(":memory:")
    con.execute("set TimeZone = 'UTC'")
    if isinstance(dp, Store):
        register(con, dp)
    version = read_version(dp) if layer == "compacted" else None
    for table in PARTITIONED:
        if layer == "compacted":
            _files_view(con, table, table_files(dp, table, version))
        else:
            _staging_view(con, table, dp)
    _costs_view(con, dp)
    for name in STAGING:
        con.sql(sql_text(name)).create_view(name)
    return con


def _files_view(con: duckdb.DuckDBPyConnection, table: str, files: list[str]) -> None:
    if files:
        con.sql(_FILES_SQL, params={"files": files}).create_view(table)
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


def _staging_view(con: duckdb.DuckDBPyConnection, table: str, root: Root) -> None:
    from pipeline.core import tables
    from pipeline.formats import compact

    glob: str | list[str]
    if isinstance(root, Store):
        # the partitions of one listing, named one by one: a glob would be listed again by
        # every query
        parts = [n.split("/") for n in root.list(table)]
        glob = [
            root.url_of("/".join(p))
            for p in parts
            if len(p) == 3 and p[1].startswith("trace=") and p[2] == tables.PART
        ]
        found = bool(glob)
    else:
        folder = getattr(root, table)
        glob = str(folder / "trace=*" / tables.PART)
        found = any(folder.glob(f"trace=*/{tables.PART}"))
    if not found:
        _empty_view(con, table)
        return
    columns = ", ".join(
        [f'"{c}"' for c in (*tables.schema(table).names, "trace")]
        + [
            f'make_timestamp_ns("{ns}")::timestamptz_ns as "{utc}"'
            for ns, utc in compact.utc_columns(table).items()
        ]
    )
    con.sql(_HIVE_SQL.format(columns=columns), params={"glob": glob}).create_view(table)


@cache
def _declared_columns(table: str) -> tuple[tuple[str, str], ...]:
    """(name, type) of the columns of ``schemas/parquet/<table>.json`` (the Arrow schema is
    pipeline.core.tables.schema)."""
    doc = json.loads((paths.SCHEMAS / "parquet" / f"{table}.json").read_text())
    return tuple((c["name"], c["type"]) for c in doc["columns"])


def _open_lookup(
    con: duckdb.DuckDBPyConnection, file: str
) -> tuple[duckdb.DuckDBPyRelation | None, str]:
    """The cost lookup ``file`` (a path or URL) as a relation, or None and why it cannot be read
    (one line)."""
    try:
        rel = con.sql(_FILE_SQL, params={"file": file})
    except duckdb.Error as exc:
        return None, f"not a readable Parquet cost lookup ({' '.join(str(exc).split())})"
    if tuple(rel.columns) != tuple(c for c, _ in _declared_columns("costs")):
        return None, "columns differ from the declared costs leaf table"
    return rel, ""


def lookup_fault(file: Path | Store) -> str | None:
    """Why the cost lookup ``file`` (or the one of a Store root) cannot be read, in one line;
    None when it can, or when there is none."""
    if not _has_lookup(file):
        return None
    con = duckdb.connect(":memory:")
    try:
        if isinstance(file, Store):
            register(con, file)
        rel, fault = _open_lookup(con, _lookup_file(file))
    finally:
        con.close()
    return None if rel is not None else fault


def _has_lookup(file: Path | Store) -> bool:
    return file.exists(COSTS) if isinstance(file, Store) else file.is_file()


def _lookup_file(file: Path | Store) -> str:
    return file.url_of(COSTS) if isinstance(file, Store) else str(file)


def _costs_view(con: duckdb.DuckDBPyConnection, root: Root) -> None:
    file = root if isinstance(root, Store) else root.costs
    if not _has_lookup(file):
        _empty_view(con, "costs", segment=False)
        return
    rel, fault = _open_lookup(con, _lookup_file(file))
    if rel is None:
        raise LookupFileError(f"{_lookup_file(file)}: {fault}; `sitcost train` writes it again")
    rel.create_view("costs")


def sql_text(name: str) -> str:
    """The text of ``sql/<name>.sql``."""
    return (paths.SQL / f"{name}.sql").read_text()


def query(dp: Root, name: str, **params: Any) -> pl.DataFrame:
    """Run ``sql/<name>.sql`` over the dataset's views with ``params`` bound as ``$name``."""
    con = connect(dp)
    try:
        out: pl.DataFrame = con.sql(sql_text(name), params=params).pl()
        return out
    finally:
        con.close()
