"""The object-store root against a real S3 server (moto's server mode on 127.0.0.1)."""

from __future__ import annotations

import io
from pathlib import Path

import duckdb
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.core.errors import UsageError
from pipeline.core.store import Store, is_url


def test_urls_are_checked() -> None:
    assert is_url("s3://bucket/x") and not is_url("/data") and not is_url("file:///data")
    for bad in ("s3://B/x", "s3://bucket/x?y=1", "s3://key:secret@bucket/x", "s3://bucket/a/../b"):
        with pytest.raises(UsageError):
            Store(bad)
    assert Store("s3://bucket/a/b/").url == "s3://bucket/a/b"
    with pytest.raises(UsageError, match=r"\.\."):
        Store("s3://bucket/a").key("../b")


def test_objects_are_written_whole_and_listed(s3_root: str, tmp_path: Path) -> None:
    store = Store(s3_root)
    assert store.list() == {} and store.stat("raw/a.mcap") is None
    store.write_bytes("raw/a.mcap", b"abc")
    local = tmp_path / "b.bin"
    local.write_bytes(b"hello")
    store.put(local, "raw/sub/b.bin")
    listed = store.list()
    assert list(listed) == ["raw/a.mcap", "raw/sub/b.bin"]
    assert listed["raw/a.mcap"].size == 3 and listed["raw/a.mcap"].tag
    with store.open("raw/sub/b.bin") as f:
        f.seek(1)
        assert f.read(3) == b"ell"
    store.get("raw/a.mcap", tmp_path / "got" / "a.mcap")
    assert (tmp_path / "got" / "a.mcap").read_bytes() == b"abc"
    before = listed["raw/a.mcap"].tag
    store.write_bytes("raw/a.mcap", b"abd")
    assert store.stat("raw/a.mcap") is not None and store.stat("raw/a.mcap").tag != before  # type: ignore[union-attr]
    store.delete_folder("raw/sub")
    store.delete("raw/nothing")
    assert list(store.list()) == ["raw/a.mcap"]


def test_conditional_puts(s3_root: str) -> None:
    store = Store(s3_root)
    assert store.create(".lock", b"one")
    assert not store.create(".lock", b"two")
    assert store.read_bytes(".lock") == b"one"
    tag = store.stat(".lock").tag  # type: ignore[union-attr]
    assert store.replace(".lock", b"three", tag)
    assert not store.replace(".lock", b"four", tag)  # its tag has changed
    assert store.read_bytes(".lock") == b"three"


def test_polars_duckdb_and_pyarrow_read_the_same_rows(s3_root: str) -> None:
    store = Store(s3_root)
    for trace in ("a", "b"):
        buf = io.BytesIO()
        pq.write_table(pa.table({"x": [1, 2, 3]}), buf)
        store.write_bytes(f"events/trace={trace}/part-0.parquet", buf.getvalue())
    con = duckdb.connect()
    store.register(con)
    glob = store.url_of("events/*/*.parquet")
    got = con.sql(f"select trace, sum(x) from read_parquet('{glob}') group by 1 order by 1")
    assert got.fetchall() == [("a", 6), ("b", 6)]
    frame = pl.read_parquet(store.url_of("events/trace=a/part-0.parquet"))
    assert frame["x"].to_list() == [1, 2, 3]
    table = pq.read_table(store.key("events"), filesystem=store.pyarrow_fs())
    assert table.num_rows == 6


def test_a_store_travels_as_its_url(s3_root: str) -> None:
    import pickle

    store = Store(s3_root)
    store.write_bytes("x", b"1")
    copy = pickle.loads(pickle.dumps(store))
    assert copy == store and copy.read_bytes("x") == b"1"
