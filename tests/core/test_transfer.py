"""Batches of objects on the real test S3 server: missing ones left out, none half-written."""

from __future__ import annotations

from pathlib import Path

from pipeline.core.store import Store
from pipeline.core.transfer import delete_many, fetch_many, read_many, stat_many, write_many


def test_batches_read_write_stat_and_delete(s3_root: str, tmp_path: Path) -> None:
    store = Store(s3_root)
    objects = {f"t/trace={i}/part-0.parquet": bytes([i]) * (i + 1) for i in range(5)}
    write_many(store, objects)
    assert {n: st.size for n, st in store.list().items()} == {n: len(b) for n, b in objects.items()}
    names = [*objects, "t/trace=9/part-0.parquet"]
    assert read_many(store, names) == objects  # the missing one left out
    assert stat_many(store, names) == {n: store.stat(n) for n in objects}
    assert fetch_many(store, names, tmp_path) == sorted(objects)
    assert {n: (tmp_path / n).read_bytes() for n in objects} == objects
    delete_many(store, names)
    assert store.list() == {} and read_many(store, names) == {} and stat_many(store, []) == {}
