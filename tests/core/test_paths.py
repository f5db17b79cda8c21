"""Trace ids as partition values: safe for every reader, one id per file stem."""

from __future__ import annotations

from pathlib import Path

import duckdb
import polars as pl
import pyarrow as pa
import pyarrow.dataset as ds

from pipeline.core import tables
from pipeline.core.paths import safe_trace_id

NASTY = ["a=b", "two\nlines", "back\\slash", "run%2F7", "x" * 250, "über", "0042", "a b", "~x"]


def test_safe_stems_are_their_own_ids_and_others_get_a_hashed_one() -> None:
    for stem in ("default-0000", "0042", "robot_3.2026-01-05"):
        assert safe_trace_id(stem) == stem
    ids = [safe_trace_id(s) for s in NASTY if s != "0042"]
    assert len(set(ids)) == len(ids)
    safe = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-~")
    assert all("~" in i and len(i) <= 77 and set(i) <= safe for i in ids)
    assert safe_trace_id("a=b") != safe_trace_id("a_b") != safe_trace_id("a~b")


def test_every_reader_reads_the_same_ids_back(tmp_path: Path) -> None:
    want = sorted({safe_trace_id(s) for s in NASTY})
    folder = tmp_path / "rejects"
    for trace in want:
        row = pl.DataFrame(
            {"file": [trace], "stage": ["ingest"], "reason": ["r"], "partial": [False]}
        )
        tables.write_partition("rejects", folder, trace, row)
    glob = str(folder / "trace=*" / tables.PART)
    got_duck = (
        duckdb.connect()
        .execute(
            "select trace from read_parquet($g, hive_partitioning = true, "
            "hive_types = {'trace': varchar})",
            {"g": glob},
        )
        .fetchall()
    )
    got_polars = pl.scan_parquet(glob, hive_schema={"trace": pl.String}).collect()["trace"]
    part = ds.partitioning(pa.schema([("trace", pa.string())]), flavor="hive")
    got_arrow = ds.dataset(folder, format="parquet", partitioning=part).to_table()["trace"]
    assert sorted(t for (t,) in got_duck) == want
    assert sorted(got_polars.to_list()) == want
    assert sorted(got_arrow.to_pylist()) == want


def test_a_data_location_is_a_store_for_s3_and_a_path_otherwise(tmp_path: Path) -> None:
    from pipeline.core.errors import UsageError
    from pipeline.core.paths import data_location
    from pipeline.core.store import Store

    assert data_location("s3://fleet-logs/site/a") == Store("s3://fleet-logs/site/a")
    assert data_location("S3://fleet-logs") == Store("s3://fleet-logs")
    assert data_location("data/x") == Path("data/x")
    assert data_location(f"file://{tmp_path}/a%20b") == tmp_path / "a b"
    for bad in ("s3://fleet-logs/a?x=1", "s3://Bad_Bucket/a", "gs://bucket/a"):
        try:
            data_location(bad)
        except UsageError as exc:
            assert str(exc).startswith(bad.split("?")[0][:5]) and "\n" not in str(exc)
        else:
            raise AssertionError(f"{bad} was taken")
