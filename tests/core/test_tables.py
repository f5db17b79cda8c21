"""The Parquet tables: declared schemas, partitions written atomically and checked on read,
dirty marks for the compaction, on real partitions of processed traces."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import duckdb
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.core import paths, tables
from pipeline.core.errors import SchemaError
from pipeline.core.paths import DataPaths


def declared(table: str) -> list[str]:
    doc = json.loads((paths.SCHEMAS / "parquet" / f"{table}.json").read_text())
    return [c["name"] for c in doc["columns"]]


@pytest.mark.parametrize("table", sorted(p.stem for p in (paths.SCHEMAS / "parquet").glob("*")))
def test_every_declared_schema_loads_with_its_columns_in_order(table: str) -> None:
    got = tables.schema(table)
    assert got.names == declared(table) and "trace" not in got.names
    assert tables.empty(table).columns == got.names and tables.empty(table).height == 0


def test_schema_hash_follows_the_declared_schemas() -> None:
    assert tables.schema_hash("steps") == tables.schema_hash("steps")
    assert tables.schema_hash("steps") != tables.schema_hash("events")
    assert tables.schema_hash("steps", "events") != tables.schema_hash("events", "steps")
    assert len(tables.schema_hash("viterbi")) == 8


def test_a_partition_round_trips_and_is_hive_partitioned(
    small_dataset: DataPaths, tmp_path: Path
) -> None:
    trace = sorted(p.name.removeprefix("trace=") for p in small_dataset.steps.glob("trace=*"))[0]
    steps = tables.read_partition("steps", small_dataset.steps, trace)
    assert steps.height > 0 and steps.columns == declared("steps")
    dp = DataPaths(tmp_path / "d")
    out = tables.write_partition("steps", dp.steps, trace, steps)
    assert out == dp.steps / f"trace={trace}" / "part-0.parquet"
    assert tables.read_partition("steps", dp.steps, trace).equals(steps)
    assert pq.ParquetFile(out).metadata.row_group(0).column(0).compression == "ZSTD"
    assert not list(out.parent.glob(".*"))  # no temporary left beside it
    # DuckDB reads the folder as the pipeline's views do, with the trace from the path
    got = duckdb.execute(
        f"select trace, count(*) as n from read_parquet('{dp.steps}/*/*.parquet', "
        "hive_partitioning = true) group by trace"
    ).fetchall()
    assert got == [(trace, steps.height)]


def test_writes_and_removals_mark_the_trace_dirty(small_dataset: DataPaths, tmp_path: Path) -> None:
    dp = DataPaths(tmp_path / "d")
    tables.write_partition("rejects", dp.rejects, "t1", _reject())
    marker = tables.dirty_marker(dp.rejects, "t1")
    assert marker == dp.root / "compact" / "dirty" / "t1" and marker.is_file()
    marker.unlink()
    tables.remove_partition(dp.rejects, "t1")
    assert marker.is_file() and not tables.partition_file(dp.rejects, "t1").exists()
    marker.unlink()
    tables.remove_partition(dp.rejects, "t1")  # nothing to remove: no mark
    assert not marker.exists()


def _reject() -> pl.DataFrame:
    return pl.DataFrame(
        {"file": ["x.mcap"], "stage": ["ingest"], "reason": ["bad"], "partial": [False]}
    )


def test_conform_refuses_wrong_columns_and_uncastable_values() -> None:
    with pytest.raises(SchemaError, match="table rejects: columns"):
        tables.conform("rejects", _reject().select("stage", "file", "reason", "partial"))
    with pytest.raises(SchemaError, match="cannot cast"):
        tables.conform("rejects", _reject().with_columns(partial=pl.lit("perhaps")))
    # a castable type is cast to the declared one
    steps = tables.empty("steps").with_columns(pl.col("step").cast(pl.Int64))
    assert tables.conform("steps", steps).schema.equals(tables.schema("steps"))


def test_a_foreign_or_damaged_partition_is_a_schema_error_naming_the_file(
    small_dataset: DataPaths, tmp_path: Path
) -> None:
    trace = sorted(p.name.removeprefix("trace=") for p in small_dataset.steps.glob("trace=*"))[0]
    folder = tmp_path / "steps"
    shutil.copytree(small_dataset.steps / f"trace={trace}", folder / f"trace={trace}")
    part = tables.partition_file(folder, trace)
    got = pq.read_table(part)
    pq.write_table(got.drop_columns([got.schema.names[-1]]), part)
    with pytest.raises(SchemaError) as err:
        tables.read_partition("steps", folder, trace)
    assert str(err.value).startswith(f"{part}: schema (step int32, t_ns int64")
    assert str(err.value).endswith(") differs from the declared steps")
    assert "\n" not in str(err.value)
    part.write_bytes(part.read_bytes()[:100])
    with pytest.raises(SchemaError, match=f"{part}: cannot read Parquet"):
        tables.read_partition("steps", folder, trace)
    with pytest.raises(SchemaError, match="cannot read Parquet"):
        tables.read_partition("steps", folder, "absent")
    assert isinstance(tables.schema("steps"), pa.Schema)
