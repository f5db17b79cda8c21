"""remote_trace_task, the per-trace entry point on an object-store root, on the real test S3
server: raw inputs as a listing gives them, a rosbag2 folder's objects processed to the local
bytes, a second call doing nothing, ``force``, a raw object gone."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.wiring.remote import (
    for_store,
    object_key,
    raw_inputs,
    remote_trace_task,
    trace_of,
)
from pipeline.wiring.run import process_traces
from pipeline.wiring.shells import Settings
from tests.nav2_bags import straight_run


def test_raw_inputs_are_what_a_local_raw_folder_gives(s3_root: str) -> None:
    store = Store(s3_root)
    for name in (
        "raw/a.mcap", "raw/b.db3", "raw/notes.txt", "raw/.mcap", "raw/bag/metadata.yaml",
        "raw/bag/bag_0.mcap", "raw/.hidden/x.mcap", "raw/c d.mcap", "steps/x",
    ):  # fmt: skip
        store.write_bytes(name, name.encode())
    got = raw_inputs(store.list())
    assert list(got) == ["raw/a.mcap", "raw/b.db3", "raw/bag", "raw/c d.mcap"]
    assert sorted(got["raw/bag"]) == ["raw/bag/bag_0.mcap", "raw/bag/metadata.yaml"]
    assert [trace_of(n, n == "raw/bag") for n in got] == ["a", "b", "bag", trace_of("c d", True)]
    st = got["raw/a.mcap"]["raw/a.mcap"]
    assert object_key("raw/a.mcap", got["raw/a.mcap"]) == f"etag:{st.size}:{st.tag}"
    key = object_key("raw/bag", got["raw/bag"])
    assert key.startswith("bag_0.mcap:18:") and ",metadata.yaml:21:" in key
    store.write_bytes("raw/a.mcap", b"other bytes")  # new bytes, a new key
    again = raw_inputs(store.list())["raw/a.mcap"]
    assert object_key("raw/a.mcap", again) != object_key("raw/a.mcap", got["raw/a.mcap"])


def test_a_rosbag2_folder_on_a_bucket_gives_the_local_bytes(s3_root: str, tmp_path: Path) -> None:
    local = DataPaths(tmp_path / "local")
    bag = straight_run().write_rosbag2(local.raw / "run1")
    process_traces(local, [bag], Settings(), progress=False)
    store = Store(s3_root)
    for f in sorted(bag.iterdir()):
        store.put(f, f"raw/run1/{f.name}")
    settings = for_store(Settings(), store)
    trace, ran, _, row = remote_trace_task(s3_root, "raw/run1", settings)
    assert trace == "run1" and [m.stage for m in ran] == ["ingest", "viterbi", "traversals"]
    assert row is not None and row.raw == "raw/run1" and row.stats == b""
    parts = sorted(p for p in local.root.rglob("part-0.parquet"))
    assert parts
    for p in parts:
        name = p.relative_to(local.root).as_posix()
        assert store.read_bytes(name) == p.read_bytes(), name
    assert store.exists("compact/dirty/run1")
    before = store.list()
    assert remote_trace_task(s3_root, "raw/run1", settings)[1] == []  # up to date: nothing
    assert store.list() == before
    forced = remote_trace_task(store, "raw/run1", settings, force=True)[1]
    assert [m.stage for m in forced] == ["ingest", "viterbi", "traversals"]
    assert store.list() == before  # the same bytes: nothing written again


def test_a_raw_object_gone_is_skipped_and_nothing_is_written(s3_root: str) -> None:
    store = Store(s3_root)
    trace, ran, _, row = remote_trace_task(s3_root, "raw/none.mcap", Settings())
    assert (trace, row) == ("none", None)
    assert [(m.stage, m.status) for m in ran] == [("process", "skipped")]
    assert "raw/none.mcap: removed during the run" in ran[0].reason
    assert store.list() == {}


def test_the_scratch_root_is_removed(
    s3_root: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    store = Store(s3_root)
    store.write_bytes("raw/bad.mcap", b"not a trace")
    _, ran, _, _ = remote_trace_task(s3_root, "raw/bad.mcap", Settings())
    assert [(m.stage, m.status) for m in ran] == [("ingest", "rejected")]
    assert list(tmp_path.iterdir()) == []
