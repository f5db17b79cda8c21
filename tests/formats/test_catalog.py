"""What a dataset holds: trace rows, zones, stored worlds, recompiled models, the dataset's
world and the compacted tables, on the processed small traces (real Parquet, real worlds)."""

from __future__ import annotations

import shutil
from pathlib import Path

import orjson
import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.errors import TraceError
from pipeline.core.paths import DataPaths
from pipeline.formats import catalog
from pipeline.formats.compact import compact
from pipeline.model.pomdp import compile_world
from pipeline.model.world import parse_world


@pytest.fixture
def copy(small_dataset: DataPaths, tmp_path: Path) -> DataPaths:
    """A writable copy of the processed small dataset."""
    shutil.copytree(small_dataset.root, tmp_path / "d")
    return DataPaths(tmp_path / "d")


def first_trace(dp: DataPaths) -> str:
    return catalog.ingested_traces(dp)[0]


def test_ingested_traces_and_scan_read_the_compacted_layer(small_dataset: DataPaths) -> None:
    traces = catalog.ingested_traces(small_dataset)
    staged = sorted(p.name.removeprefix("trace=") for p in small_dataset.traces.glob("trace=*"))
    assert traces == staged and len(traces) == 6
    events = catalog.scan(small_dataset, "events").collect()
    assert events.height > 0 and set(events["trace"]) <= set(traces)
    assert {"entry_utc", "exit_utc"} <= set(events.columns)  # the compacted layer's twins


def test_scan_of_a_table_without_rows_is_empty_with_its_schema(copy: DataPaths) -> None:
    got = catalog.scan(copy, "recoveries").collect()
    assert got.height == 0 and "trace" in got.columns


def test_trace_row_zone_and_model(small_dataset: DataPaths) -> None:
    trace = first_trace(small_dataset)
    row = catalog.trace_row(small_dataset, trace)
    assert row["kind"] == "robot" and str(row["file"]).endswith(".mcap")
    assert catalog.trace_zone(small_dataset, trace) == "America/New_York"
    model = catalog.trace_model(small_dataset, trace)
    assert model.hash == row["model_hash"]
    assert model.world.name == "wean-lobby" == catalog.dataset_world(small_dataset).name


def test_a_trace_without_a_zone_reads_as_utc(copy: DataPaths) -> None:
    trace = first_trace(copy)
    row = tables.read_partition("traces", copy.traces, trace)
    meta = orjson.loads(row["meta"][0])
    del meta["timezone"]
    row = row.with_columns(meta=pl.lit(orjson.dumps(meta).decode()))
    tables.write_partition("traces", copy.traces, trace, row)
    assert catalog.trace_zone(copy, trace) == "UTC"


def test_an_altered_or_missing_world_is_a_trace_error(copy: DataPaths) -> None:
    trace = first_trace(copy)
    row = catalog.trace_row(copy, trace)
    world = copy.worlds / f"{row['world_hash']}.yaml"
    world.write_text(world.read_text().replace("kind: end", "kind: door", 1))
    with pytest.raises(TraceError, match="it was altered"):
        catalog.trace_model(copy, trace)
    world.unlink()
    with pytest.raises(TraceError, match="not attached or stored"):
        catalog.trace_model(copy, trace)
    with pytest.raises(TraceError, match="is not a hex hash"):
        catalog.stored_world(copy, "../../etc/passwd", "x.mcap")


def test_a_model_hash_that_differs_is_a_trace_error(small_dataset: DataPaths) -> None:
    row = dict(catalog.trace_row(small_dataset, first_trace(small_dataset)))
    assert catalog.row_model(small_dataset, row).hash == row["model_hash"]
    row["noise"] = orjson.dumps({**orjson.loads(str(row["noise"])), "turn_fail": 0.5}).decode()
    with pytest.raises(TraceError, match="differs from the recorded"):
        catalog.row_model(small_dataset, row)


def test_noise_from_json_names_the_fault() -> None:
    good = catalog.noise_from_json('{"sensor_false": 0.1, "advance": [0.1, 0.8, 0.1], '
                                   '"turn_fail": 0.05}')  # fmt: skip
    assert good.advance == (0.1, 0.8, 0.1)
    for text, fault in (
        ("not json", "noise model is malformed"),
        ('{"advance": [1, 0, 0], "turn_fail": 0}', "missing key 'sensor_false'"),
        ('{"sensor_false": 0, "advance": [1, 0], "turn_fail": 0}', "2 probabilities, not 3"),
    ):
        with pytest.raises(TraceError, match=fault) as err:
            catalog.noise_from_json(text, "t.mcap")
        assert str(err.value).startswith("t.mcap: ")


def test_dataset_world_needs_traces_and_one_world(copy: DataPaths, tmp_path: Path) -> None:
    with pytest.raises(TraceError, match="no ingested traces"):
        catalog.dataset_world(DataPaths(tmp_path / "empty"))
    with pytest.raises(TraceError, match="0 robot worlds"):
        catalog.dataset_world(copy, "exposition")
    # a second world in the dataset: it must be named
    trace = first_trace(copy)
    row = tables.read_partition("traces", copy.traces, trace)
    world = catalog.stored_world(copy, str(row["world_hash"][0]), "x")
    text = (copy.worlds / f"{world.hash}.yaml").read_text().replace("name: wean-lobby", "name: w2")
    other = parse_world(text)
    (copy.worlds / f"{other.hash}.yaml").write_text(text)
    model = compile_world(other, catalog.noise_from_json(str(row["noise"][0])))
    row = row.with_columns(world=pl.lit("w2"), world_hash=pl.lit(other.hash))
    row = row.with_columns(model_hash=pl.lit(model.hash))
    tables.write_partition("traces", copy.traces, trace, row)
    compact(copy)
    with pytest.raises(TraceError, match=r"2 robot worlds in the dataset \(w2, wean-lobby\)"):
        catalog.dataset_world(copy)
    assert catalog.dataset_world(copy, "w2").name == "w2"
    assert catalog.trace_model(copy, trace).hash == model.hash
