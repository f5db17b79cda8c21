"""DuckDB views over the Parquet folders and the training-set query, on a real events dataset."""

from __future__ import annotations

from pathlib import Path

import duckdb
import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.core import tables
from pipeline.core.errors import LookupFileError
from pipeline.core.paths import DataPaths
from pipeline.formats import compact, db
from pipeline.model.costs import FEATURES, leaf_schema
from tests import lobby_events as le


@pytest.fixture(scope="module")
def dp(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    return le.write_dataset(tmp_path_factory.mktemp("lobby"))


def test_views_read_every_partition_with_the_trace_as_text(dp: DataPaths) -> None:
    con = db.connect(dp)
    got = con.sql("select trace, count(*) as n from events group by trace order by trace").pl()
    assert got["trace"].to_list() == [f"t{i:02d}" for i in range(le.TRACES)]
    assert got["n"].sum() == sum(le.COUNTS.values()) + 30


def test_numeric_looking_trace_ids_stay_text(tmp_path: Path) -> None:
    dp = DataPaths(tmp_path)
    df = le.events_frame().head(3).with_columns(event=pl.int_range(3, dtype=pl.Int32))
    tables.write_partition("events", dp.events, "0042", df.select(tables.schema("events").names))
    compact.compact(dp)
    for layer in db.LAYERS:
        got = db.connect(dp, layer).sql("select distinct trace from events").fetchall()
        assert got == [("0042",)]


def test_missing_folders_are_empty_views_of_the_declared_schema(tmp_path: Path) -> None:
    con = db.connect(DataPaths(tmp_path))
    arrow = duckdb.connect(":memory:")
    for table in db.PARTITIONED:
        rel = con.sql(f"select * from {table}")
        assert rel.columns == compact.segment_schema(table).names
        # the same column types as a segment's, made without Arrow
        arrow.from_arrow(compact.segment_schema(table).empty_table()).create_view(table)
        assert con.sql(f"describe {table}").fetchall() == arrow.sql(f"describe {table}").fetchall()
        assert rel.columns[: len(tables.schema(table)) + 1] == [
            *tables.schema(table).names,
            "trace",
        ]
        assert rel.fetchall() == []
    arrow.from_arrow(leaf_schema().empty_table()).create_view("costs")
    assert con.sql("describe costs").fetchall() == arrow.sql("describe costs").fetchall()
    assert db.query(
        DataPaths(tmp_path), "training_set", min_events=25, half_life_days=None
    ).is_empty()


def test_training_set_leaves_out_sparse_arcs_and_recoveries(dp: DataPaths) -> None:
    ts = db.query(dp, "training_set", min_events=25, half_life_days=None)
    counts = ts.group_by("arc").len()
    assert set(counts["arc"]) == {a for a, n in le.COUNTS.items() if n >= 25}
    assert dict(counts.iter_rows()) == {a: n for a, n in le.COUNTS.items() if n >= 25}
    assert (
        ts["weight"].to_numpy().max() < 10
    )  # the recovery events (weight 30) are not training data
    assert set(FEATURES) <= set(ts.columns)
    assert (ts["sample_weight"] == ts["support_share"]).all()
    assert ts.select(["arc", "trace", "event"]).equals(
        ts.select(["arc", "trace", "event"]).sort(["arc", "trace", "event"])
    )


def test_min_events_is_a_bound_parameter(dp: DataPaths) -> None:
    ts = db.query(dp, "training_set", min_events=200, half_life_days=None)
    assert set(ts["arc"]) == {12, 13}
    left = db.query(dp, "arc_events", min_events=200).filter(~pl.col("kept"))
    assert set(left["arc"]) == {a for a, n in le.COUNTS.items() if n < 200}


def test_half_life_weights_older_events_less(dp: DataPaths) -> None:
    ts = db.query(dp, "training_set", min_events=25, half_life_days=7.0)
    factor = (ts["sample_weight"] / ts["support_share"]).to_numpy()
    expect = 0.5 ** (ts["age_days"].to_numpy() / 7.0)
    assert np.abs(factor - expect).max() < 1e-12
    assert factor.max() <= 1.0 and factor.min() < 0.25  # three weeks of data


def test_the_staging_view_keeps_traversals_with_a_weight(dp: DataPaths, tmp_path: Path) -> None:
    con = db.connect(dp)
    kinds = con.sql("select distinct kind from stg_traversals").fetchall()
    assert kinds == [("traversal",)]  # the 30 recovery events on arc 12 stay out
    assert con.sql("select count(*) from stg_traversals").fetchall() == [(sum(le.COUNTS.values()),)]
    empty = db.connect(DataPaths(tmp_path))  # a young dataset: an empty view, not an error
    assert empty.sql("select count(*) from stg_traversals").fetchall() == [(0,)]


def test_a_lookup_that_is_not_the_leaf_table_is_refused_in_one_line(tmp_path: Path) -> None:
    dp = DataPaths(tmp_path)
    dp.models.mkdir(parents=True)
    assert db.lookup_fault(dp.costs) is None  # none yet: an empty view
    pq.write_table(pa.table({"x": ["x"]}), dp.costs)  # what `sql --parquet` could once write
    assert db.lookup_fault(dp.costs) == "columns differ from the declared costs leaf table"
    dp.costs.write_bytes(b"PAR1 not really")
    fault = db.lookup_fault(dp.costs)
    assert fault is not None and fault.startswith("not a readable Parquet cost lookup (")
    with pytest.raises(LookupFileError, match=r"`sitcost train` writes it again$") as err:
        db.connect(dp)
    assert "\n" not in str(err.value) and str(err.value).startswith(f"{dp.costs}: ")


# ------------------------------------------------------------------ issue 27: an s3:// root
def test_the_views_on_a_bucket_answer_as_on_disk(small_dataset: DataPaths, s3_root: str) -> None:
    from pipeline.core.store import Store
    from pipeline.interfaces.commands.root import copy_root

    store = Store(s3_root)
    list(copy_root(small_dataset.root, store))
    for layer in db.LAYERS:
        local, remote = db.connect(small_dataset, layer), db.connect(store, layer)
        for table in (*db.PARTITIONED, "costs", *db.STAGING):
            sql = f"select * from {table}"
            assert local.sql(sql).pl().equals(remote.sql(sql).pl()), (layer, table)
    assert db.read_version(store) == compact.read_version(small_dataset)
    assert db.pending(store) == 0 and db.lookup_fault(store) is None
    store.write_bytes(db.COSTS, b"not parquet")
    assert "not a readable Parquet cost lookup" in str(db.lookup_fault(store))
    with pytest.raises(LookupFileError, match=f"{store.url_of(db.COSTS)}: not a readable"):
        db.connect(store)
