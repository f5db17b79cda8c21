"""remote_trace_task, the per-trace entry point on an object-store root, on the real test S3
server: raw inputs as a listing gives them, a rosbag2 folder's objects processed to the local
bytes, a second call doing nothing, ``force``, a raw object gone."""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import replace
from pathlib import Path

import pytest

from pipeline.core.manifest import read_manifest
from pipeline.core.paths import DataPaths
from pipeline.core.store import Stat, Store
from pipeline.wiring.remote import (
    for_store,
    object_digest,
    object_key,
    raw_inputs,
    rekeyed,
    remote_trace_task,
    trace_of,
)
from pipeline.wiring.run import process_traces
from pipeline.wiring.shells import STAGES, Settings, for_dataset, raw_digest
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


def test_a_trace_is_rekeyed_only_with_the_same_bytes_stages_and_outputs(
    small_dataset: DataPaths,
) -> None:
    """rekeyed on a local root's manifests, as a listing of its copy on a bucket would give
    them: the same content (the raw object's ETag its MD5) gives the bucket's raw key; another
    content, a multipart ETag, other settings, a partition missing, or keys already the
    bucket's give None (the stages decide)."""
    dp, trace = small_dataset, "default-0001"
    raw = dp.raw / f"{trace}.mcap"
    name = f"raw/{raw.name}"
    md5 = hashlib.md5(raw.read_bytes()).hexdigest()
    assert raw_digest(raw) == md5
    ms = {f"manifests/{s}/{trace}.json": read_manifest(dp, s, trace) for s in STAGES}
    manifests = {n: m for n, m in ms.items() if m is not None}
    listing = {
        p.relative_to(dp.root).as_posix(): Stat(p.stat().st_size, "0")
        for p in dp.root.rglob("*")
        if p.is_file()
    }
    objects = {name: Stat(raw.stat().st_size, md5)}
    settings = for_dataset(Settings(), dp)
    got = rekeyed(trace, name, objects, manifests, settings, listing)
    assert got is not None
    row, out = got
    new = object_key(name, objects)
    assert row.raw_key == new and row.raw == name and row.world.startswith("worlds/")
    old = manifests[f"manifests/ingest/{trace}.json"].key.split("|")[0]
    assert sorted(out) == sorted(manifests)
    for n, m in manifests.items():
        assert out[n] == replace(m, key=new + m.key[len(old) :])
    assert object_digest(name, {name: Stat(1, md5 + "-2")}) is None
    for args in (
        ({name: Stat(1, "0" * 32)}, manifests, settings, listing),
        ({name: Stat(1, md5 + "-2")}, manifests, settings, listing),
        (objects, manifests, replace(settings, threshold=0.7), listing),
        (objects, manifests, settings, {n: st for n, st in listing.items() if "events/" not in n}),
        (objects, out, settings, listing),
    ):
        assert rekeyed(trace, name, *args) is None
