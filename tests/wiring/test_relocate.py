"""A data root copied (``cp -a``) or moved to another folder is up to date there: its index,
manifests and tables name files relative to the root, so the copy is the same bytes and a
``process`` there reruns nothing."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from pathlib import Path

import orjson
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.core.errors import UsageError
from pipeline.core.lock import LOCK_NAME
from pipeline.core.paths import DataPaths, data_root
from pipeline.interfaces.cli import main
from pipeline.wiring import index
from pipeline.wiring.run import Settings, process_traces
from tests.data import copy_raw
from tests.nav2_bags import straight_run


def _tree(dp: DataPaths) -> dict[str, bytes]:
    """Every file of a data root by relative path (the lock file aside: it names its last
    holder)."""
    return {
        str(p.relative_to(dp.root)): p.read_bytes()
        for p in sorted(dp.root.rglob("*"))
        if p.is_file() and p.name != LOCK_NAME
    }


def _sitcost(capsys: pytest.CaptureFixture[str], root: Path | str, *argv: str) -> tuple[str, str]:
    code = main(["--data", str(root), *argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out, err


def _relocated(root: Path) -> tuple[DataPaths, DataPaths]:
    """(a ``cp -a`` copy of root, a copy of it moved with ``mv``), beside it."""
    copy = root.parent / f"{root.name}-copy"
    moved = root.parent / f"{root.name}-moved"
    subprocess.run(["cp", "-a", str(root), str(copy)], check=True)
    subprocess.run(["cp", "-a", str(root), str(root.parent / "tmp")], check=True)
    subprocess.run(["mv", str(root.parent / "tmp"), str(moved)], check=True)
    return DataPaths(copy), DataPaths(moved)


def _assert_up_to_date_where_it_lands(
    capsys: pytest.CaptureFixture[str], dp: DataPaths, n: int
) -> None:
    want = _tree(dp)
    assert "manifests/processed.parquet" in want and "compact/current.json" in want
    rows = index.read(dp)
    assert len(rows) == n and all(not os.path.isabs(r.raw) for r in rows.values())
    assert all(r.raw.startswith("raw/") for r in rows.values())
    for other in _relocated(dp.root):
        _, err = _sitcost(capsys, other.root, "process")
        assert f"{n} traces up to date (processed index), 0 to check" in err
        assert "0 stage runs" in err
        assert _tree(other) == want  # the index too: nothing in it names the old folder
    copy = DataPaths(dp.root.parent / f"{dp.root.name}-copy")
    _sitcost(capsys, dp.root, "train")
    _sitcost(capsys, copy.root, "train")
    assert _tree(copy) == _tree(dp)  # the models too
    q = "select trace, arc, count(*) n from events group by all order by all"
    got, _ = _sitcost(capsys, copy.root, "sql", q)
    assert got == _sitcost(capsys, dp.root, "sql", q)[0] and got.count("\n") > 2


def test_a_copied_or_moved_root_is_up_to_date_and_the_same_bytes(
    small_raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dp = copy_raw(small_raw, tmp_path / "a", n=3)
    _sitcost(capsys, f"file://{dp.root}", "process")
    _assert_up_to_date_where_it_lands(capsys, dp, 3)


def test_a_root_with_a_rosbag2_bag_is_up_to_date_where_it_lands(
    small_raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dp = copy_raw(small_raw, tmp_path / "a", n=1)
    straight_run().write_rosbag2(dp.raw / "nav2-run")
    _, err = _sitcost(capsys, dp.root, "process")
    assert "nav2-run: ingest:ok" in err
    assert sorted(index.read(dp)) == ["default-0000", "nav2-run"]
    assert index.read(dp)["nav2-run"].raw == "raw/nav2-run"
    _assert_up_to_date_where_it_lands(capsys, dp, 2)


def test_two_roots_of_one_dataset_differ_only_in_their_index_stats(
    small_raw: Path, tmp_path: Path
) -> None:
    a = copy_raw(small_raw, tmp_path / "a", n=2)
    b = copy_raw(small_raw, tmp_path / "elsewhere" / "b", n=2)
    for dp in (a, b):
        process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    ta, tb = _tree(a), _tree(b)
    idx = "manifests/processed.parquet"
    ta.pop(idx), tb.pop(idx)  # its stats hold the times these files were written
    assert ta == tb
    ra, rb = index.read(a), index.read(b)
    assert [r[:5] for r in ra.values()] == [r[:5] for r in rb.values()]


def _old_index(dp: DataPaths) -> None:
    """Rewrite dp's index as the format before this one stored it: absolute paths, and the
    (size, mtime_ns, inode) of each file."""
    check = index.Checker(dp)
    rows = []
    for r in index.read(dp).values():
        n = len(r.stats) // 16
        pairs = struct.unpack(f"<{2 * n}q", r.stats)
        old = b"".join(struct.pack("<3q", pairs[2 * i], pairs[2 * i + 1], 7) for i in range(n))
        world = check.root.full(r.world) if r.world else ""
        rows.append((r.trace, os.path.abspath(check.root.full(r.raw)), r.raw_key, r.settings,
                     world, old))  # fmt: skip
    cols = list(zip(*rows, strict=True))
    schema = pa.schema([(f.name, f.type) for f in pq.read_schema(index.index_file(dp))])
    table = pa.table(dict(zip(schema.names, cols, strict=True)), schema=schema)
    pq.write_table(table.replace_schema_metadata({"sitcost_index": "2"}), index.index_file(dp))


def test_a_root_indexed_with_absolute_paths_is_read_and_rewritten(
    small_raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dp = copy_raw(small_raw, tmp_path / "a", n=2)
    _sitcost(capsys, dp.root, "process")
    want = _tree(dp)
    _old_index(dp)
    moved = DataPaths(tmp_path / "b")
    shutil.move(dp.root, moved.root)  # its old rows name files that are no longer there
    _, err = _sitcost(capsys, moved.root, "process")
    assert "0 stage runs" in err and "(processed index)" not in err  # the slow way, once
    assert _tree(moved) == want
    _, err = _sitcost(capsys, moved.root, "process")
    assert "2 traces up to date (processed index), 0 to check" in err


def test_a_raw_file_outside_the_root_keeps_its_absolute_path(
    small_raw: Path, tmp_path: Path
) -> None:
    outside = sorted(small_raw.glob("*.mcap"))[:1]
    dp = DataPaths(tmp_path / "a")
    process_traces(dp, outside, Settings(), progress=False)
    (row,) = index.read(dp).values()
    assert row.raw == os.path.abspath(outside[0]) and row.world.startswith("worlds/")
    assert process_traces(dp, outside, Settings(), progress=False) == []
    copy = DataPaths(tmp_path / "b")
    subprocess.run(["cp", "-a", str(dp.root), str(copy.root)], check=True)
    assert process_traces(copy, outside, Settings(), progress=False) == []
    assert index.read(copy) == index.read(dp)


def test_data_roots_by_path_or_file_url(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert data_root("data/x") == Path("data/x")
    assert data_root(f"file://{tmp_path}/a%20b") == tmp_path / "a b"
    assert data_root(f"FILE://localhost{tmp_path}") == tmp_path
    for url, says in (
        ("s3://bucket/prefix", "s3:// data roots (object storage) are not supported yet"),
        ("gs://bucket", "gs:// data roots (object storage) are not supported yet"),
        ("file://host/x", "a file:// URL of another host (host)"),
        ("file:///x?y=1", "nothing after it"),
    ):
        with pytest.raises(UsageError) as got:
            data_root(url)
        assert str(got.value).startswith(f"{url}: ") and says in str(got.value)
        # a root by URL, for the commands that take one (sql does, eval does not yet)
        command = ["eval"] if url.startswith("s3:") else ["sql", "select 1"]
        assert main(["--data", url, *command]) == 2
        err = capsys.readouterr().err
        if url.startswith("s3:"):
            says = "sitcost eval: takes a local data root, not s3://bucket/prefix"
        assert err.count("\n") == 1 and says in err


def test_sitcost_data_may_be_a_file_url(
    small_raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dp = copy_raw(small_raw, tmp_path / "a", n=1)
    monkeypatch.setenv("SITCOST_DATA", f"file://{dp.root}")
    assert main(["process"]) == 0
    assert orjson.loads(dp.manifest("traversals", "default-0000").read_bytes())["status"] == "ok"
