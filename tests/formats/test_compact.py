"""The compacted layer against the staging layer it is built from, on real processed traces."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats import compact, db
from pipeline.interfaces.cli import main
from pipeline.wiring import shells
from pipeline.wiring.run import Settings
from tests.data import processed


def _views(dp: DataPaths, layer: str) -> dict[str, pa.Table]:
    """Every view's rows, in one order, per table."""
    con = db.connect(dp, layer)
    try:
        return {
            t: con.sql(f"select * from {t} order by all").to_arrow_table() for t in db.PARTITIONED
        }
    finally:
        con.close()


def _assert_layers_equal(dp: DataPaths) -> None:
    staging, compacted = _views(dp, "staging"), _views(dp, "compacted")
    for table in db.PARTITIONED:
        assert compacted[table].schema == staging[table].schema, table
        assert compacted[table].equals(staging[table]), table


def _canonical(dp: DataPaths, tmp: Path, leaf_traces: int) -> None:
    """The incremental layer lists the same files as one built from scratch."""
    fresh = DataPaths(tmp)
    shutil.copytree(dp.root, fresh.root, ignore=shutil.ignore_patterns("compact"))
    compact.compact(fresh, leaf_traces=leaf_traces)
    got, want = compact.read_version(dp), compact.read_version(fresh)
    assert got is not None and want is not None
    assert {p: (lf.index, lf.files) for p, lf in got.leaves.items()} == {
        p: (lf.index, lf.files) for p, lf in want.leaves.items()
    }


def _process(dp: DataPaths) -> None:
    assert main(["--data", str(dp.root), "process"]) == 0


@pytest.fixture
def grown(small_raw: Path, tmp_path: Path) -> DataPaths:
    """Four of the small traces processed, compacted into leaves of at most two traces."""
    dp = processed(small_raw, tmp_path / "d", 4)
    compact.compact(dp, leaf_traces=2)  # a rebuild: 4 traces in 2+ leaves
    return dp


def test_adds_reprocessing_and_removals_keep_the_layers_equal(
    grown: DataPaths, small_raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    v1 = compact.read_version(grown)
    assert v1 is not None and len(v1.leaves) >= 2
    _assert_layers_equal(grown)
    raws = sorted(small_raw.glob("*.mcap"))
    # adds: the new traces' leaves split; untouched leaves keep their files
    for f in raws[4:]:
        shutil.copy2(f, grown.raw / f.name)
    _process(grown)
    v2 = compact.read_version(grown)
    assert v2 is not None and v2.number == v1.number + 1 and v2.leaf_traces == 2
    assert compact.traces(grown) == sorted(f.stem for f in raws)
    _assert_layers_equal(grown)
    _canonical(grown, tmp_path / "fresh2", 2)
    # re-processing a changed trace: another run's log under the name of default-0001
    shutil.copy(raws[5], grown.raw / raws[1].name)
    _process(grown)
    _assert_layers_equal(grown)
    con = db.connect(grown)
    steps = dict(con.sql("select trace, count(*) from steps group by trace").fetchall())
    assert steps["default-0001"] == steps["default-0005"]
    # removal of a raw file: its rows leave both layers
    (grown.raw / raws[2].name).unlink()
    _process(grown)
    assert "whose file is gone: default-0002" in capsys.readouterr().err
    assert "default-0002" not in compact.traces(grown)
    _assert_layers_equal(grown)
    _canonical(grown, tmp_path / "fresh3", 2)
    assert compact.pending(grown) == 0
    # nothing changed: no new version
    before = compact.read_version(grown)
    _process(grown)
    assert compact.read_version(grown) == before


class Killed(Exception):
    """Stands for the process dying in the middle of a compaction."""


def test_a_killed_compaction_leaves_the_previous_version_readable(
    grown: DataPaths, small_raw: Path
) -> None:
    before, v1 = _views(grown, "compacted"), compact.read_version(grown)
    raws = sorted(small_raw.glob("*.mcap"))
    for f in raws[4:]:
        shutil.copy2(f, grown.raw / f.name)
    shutil.copy(raws[5], grown.raw / raws[0].name)
    for f in sorted(grown.raw.glob("*.mcap")):
        shells.process_trace(
            grown, f, Settings()
        )  # staging only: as a run killed before compacting

    def dies_halfway(fn: Any, items: list[Any]) -> list[Any]:
        for item in items[: len(items) // 2]:
            fn(item)
        raise Killed

    with pytest.raises(Killed):
        compact.compact(grown, mapper=dies_halfway)
    assert compact.read_version(grown) == v1
    after = _views(grown, "compacted")
    assert all(after[t].equals(before[t]) for t in db.PARTITIONED)
    assert compact.pending(grown) == 3  # the marks it took count for the next one
    compact.compact(grown)
    _assert_layers_equal(grown)
    assert compact.pending(grown) == 0


def test_one_trace_filters_can_skip_row_groups(grown: DataPaths) -> None:
    for f in compact.table_files(grown, "beliefs"):
        meta = pq.ParquetFile(f).metadata
        col = meta.schema.names.index("trace")
        for i in range(meta.num_row_groups):
            stats = meta.row_group(i).column(col).statistics
            assert stats is not None and stats.has_min_max
    got = db.connect(grown).sql("select count(*) from beliefs where trace = 'default-0003'")
    assert got.fetchall()[0][0] > 0


def test_timestamps_are_utc_nanoseconds_beside_the_ns_columns(grown: DataPaths) -> None:
    con = db.connect(grown)
    for table, ns, utc in (
        ("events", "entry_ns", "entry_utc"),
        ("events", "exit_ns", "exit_utc"),
        ("steps", "t_ns", "t_utc"),
        ("traces", "start_ns", "start_utc"),
    ):
        rows = con.sql(f"select {ns}, epoch_ns({utc}), typeof({utc}) from {table}").fetchall()
        assert rows and all(a == b and kind == "TIMESTAMPTZ_NS" for a, b, kind in rows)


def test_removing_a_trace_from_a_leaf_that_stays_rewrites_it(grown: DataPaths) -> None:
    compact.compact(grown, leaf_traces=10)  # one leaf holds all four traces
    (grown.raw / "default-0001.mcap").unlink()
    _process(grown)
    assert "default-0001" not in compact.traces(grown) and len(compact.traces(grown)) == 3
    _assert_layers_equal(grown)
