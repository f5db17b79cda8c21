"""The processed index: every way it could go stale sends the trace back through process_trace,
and what it calls up to date is what process_trace would leave alone."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline.core import tables
from pipeline.core.manifest import Manifest, read_manifest, write_manifest
from pipeline.core.paths import DataPaths
from pipeline.formats.trace import read_trace
from pipeline.stages.ingest import trace_id
from pipeline.wiring import index, run, shells
from pipeline.wiring.run import Settings, process_traces
from tests.hostile import rewrite_trace


def _files(dp: DataPaths) -> list[Path]:
    return sorted(dp.raw.glob("*.mcap"))


def _run(dp: DataPaths, settings: Settings | None = None) -> dict[tuple[str, str], str]:
    ran = process_traces(dp, _files(dp), settings or Settings(), progress=False)
    return {(m.trace, m.stage): m.status for m in ran}


def _stale(dp: DataPaths, settings: Settings | None = None) -> list[str]:
    return [f.stem for f in run.check_index(dp, _files(dp), settings or Settings())[1]]


def _outputs(dp: DataPaths) -> dict[str, bytes]:
    return {
        str(p.relative_to(dp.root)): p.read_bytes()
        for p in sorted(dp.root.rglob(tables.PART))
        if "compact" not in p.parts
    }


@pytest.fixture
def indexed(small_dataset: DataPaths, tmp_path: Path) -> DataPaths:
    """A copy of the processed small dataset, run once there: every trace in the index."""
    dp = DataPaths(tmp_path / "d")
    shutil.copytree(small_dataset.root, dp.root)
    assert _run(dp) == {}  # copied with its times: up to date
    assert sorted(index.read(dp)) == [f.stem for f in _files(dp)]
    assert _stale(dp) == []
    return dp


def test_a_data_root_copied_with_its_times_is_up_to_date(
    small_dataset: DataPaths, tmp_path: Path
) -> None:
    dp = DataPaths(tmp_path / "d")
    shutil.copytree(small_dataset.root, dp.root)  # copy2: sizes and mtimes kept
    # the index names files relative to the root, and by size and mtime alone
    assert _stale(dp) == []
    assert index.read(dp) == index.read(small_dataset)
    redated = DataPaths(tmp_path / "e")
    shutil.copytree(small_dataset.root, redated.root, copy_function=shutil.copyfile)
    assert _stale(redated) == [f.stem for f in _files(redated)]  # other times: checked


def test_what_the_index_calls_up_to_date_process_trace_leaves_alone(indexed: DataPaths) -> None:
    for f in _files(indexed):
        assert shells.process_trace(indexed, f, Settings()) == []


def test_a_changed_raw_file_is_processed_again(indexed: DataPaths) -> None:
    f = _files(indexed)[1]
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    assert _stale(indexed) == [f.stem]
    assert _run(indexed)[(f.stem, "ingest")] == "ok"
    assert _stale(indexed) == []


def test_changed_settings_rerun_the_stages_they_key(indexed: DataPaths) -> None:
    other = Settings(threshold=0.7)
    assert _stale(indexed, other) == [f.stem for f in _files(indexed)]
    got = _run(indexed, other)
    assert {s for _, s in got} == {"viterbi", "traversals"}
    assert _stale(indexed, other) == [] and len(_stale(indexed)) == len(_files(indexed))


def _remove(table: str) -> Callable[[DataPaths, str], None]:
    def fn(dp: DataPaths, trace: str) -> None:
        tables.partition_file(dp.root / table, trace).unlink()

    return fn


def _alter(table: str) -> Callable[[DataPaths, str], None]:
    """Another trace's partition written over this one's, in place (same path, same inode)."""

    def fn(dp: DataPaths, trace: str) -> None:
        other = next(f.stem for f in _files(dp) if f.stem != trace)
        data = tables.partition_file(dp.root / table, other).read_bytes()
        with open(tables.partition_file(dp.root / table, trace), "r+b") as fh:
            fh.write(data)
            fh.truncate()

    return fn


def _drop_manifest(stage: str) -> Callable[[DataPaths, str], None]:
    def fn(dp: DataPaths, trace: str) -> None:
        dp.manifest(stage, trace).unlink()

    return fn


def _stale_manifest(dp: DataPaths, trace: str) -> None:
    write_manifest(dp, Manifest("viterbi", trace, "rejected", "model hash differs", key="old"))


CHANGES = {
    **{f"removed {t}": _remove(t) for t in ("traces", "steps", "beliefs", "viterbi", "events")},
    **{f"altered {t}": _alter(t) for t in ("traces", "steps", "viterbi", "events")},
    **{f"removed {s} manifest": _drop_manifest(s) for s in index.STAGES},
    "stale viterbi manifest": _stale_manifest,
}


@pytest.mark.parametrize("change", CHANGES.values(), ids=CHANGES.keys())
def test_a_removed_or_altered_output_is_rebuilt(
    indexed: DataPaths, change: Callable[[DataPaths, str], None]
) -> None:
    want = _outputs(indexed)
    trace = _files(indexed)[2].stem
    change(indexed, trace)
    assert _stale(indexed) == [trace]
    got = _run(indexed)
    assert got and {t for t, _ in got} == {trace}
    assert _outputs(indexed) == want and _stale(indexed) == []


def test_an_altered_or_removed_world_is_restored(indexed: DataPaths) -> None:
    files = _files(indexed)
    real = read_trace(files[0])
    world = indexed.worlds / f"{real.meta.world_hash}.yaml"
    assert real.world_text is not None and world.read_text() == real.world_text
    world.write_text(real.world_text.replace("description:", "description: altered", 1))
    assert _stale(indexed) == [f.stem for f in files]  # every trace of that world
    _run(indexed)
    assert world.read_text() == real.world_text and _stale(indexed) == []
    world.unlink()
    assert _stale(indexed) == [f.stem for f in files]
    _run(indexed)
    assert world.read_text() == real.world_text and _stale(indexed) == []


def test_a_trace_waiting_for_its_world_gets_no_row(indexed: DataPaths, small_raw: Path) -> None:
    bare = rewrite_trace(_files(indexed)[0], indexed.raw / "bare.mcap", world_text=None)
    # its world is the others': stored, so it is found; without it the trace would wait
    assert _run(indexed)[("bare", "traversals")] == "ok" and "bare" in index.read(indexed)
    alone = DataPaths(indexed.root.parent / "alone")
    alone.raw.mkdir(parents=True)
    shutil.copy2(bare, alone.raw / bare.name)
    assert _run(alone) == {("bare", "ingest"): "ok", ("bare", "viterbi"): "rejected"}
    assert index.read(alone) == {} and _stale(alone) == ["bare"]  # retried every run
    shutil.copy2(_files(indexed)[1], alone.raw / _files(indexed)[1].name)
    # bare sorts first: this run retries it before the other trace stores the world, the
    # next one after
    assert ("bare", "viterbi") in _run(alone) and _stale(alone) == ["bare"]
    assert _run(alone)[("bare", "traversals")] == "ok"
    assert sorted(index.read(alone)) == sorted(f.stem for f in _files(alone))


def test_a_rejection_for_a_vanished_input_gets_no_row(indexed: DataPaths) -> None:
    trace = _files(indexed)[0].stem
    m = read_manifest(indexed, "traversals", trace)
    assert m is not None
    write_manifest(indexed, Manifest("traversals", trace, "rejected", "gone", key=""))
    assert _stale(indexed) == [trace]
    row = shells.index_row(indexed, _files(indexed)[0], Settings(), [], "-")
    assert row is None  # a keyless manifest is no verdict: never taken as up to date
    _run(indexed)
    assert read_manifest(indexed, "traversals", trace) == m and _stale(indexed) == []


def test_a_removed_raw_file_drops_its_row(indexed: DataPaths) -> None:
    gone = _files(indexed)[0]
    gone.unlink()
    _run(indexed)
    assert gone.stem not in index.read(indexed)
    assert not tables.partition_file(indexed.events, gone.stem).exists()


def test_an_unreadable_index_is_rebuilt(
    indexed: DataPaths, capsys: pytest.CaptureFixture[str]
) -> None:
    index.index_file(indexed).write_bytes(b"not parquet")
    assert len(_stale(indexed)) == len(_files(indexed))
    assert "unreadable processed index, ignored" in capsys.readouterr().err
    assert _run(indexed) == {} and _stale(indexed) == []


def test_a_killed_index_write_leaves_the_old_index(
    indexed: DataPaths, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = index.index_file(indexed).read_bytes()
    f = _files(indexed)[0]
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))

    def killed(path: Path, data: bytes) -> None:
        raise KeyboardInterrupt  # as a kill in the middle of the write

    monkeypatch.setattr(index, "write_atomic", killed)
    with pytest.raises(KeyboardInterrupt):
        _run(indexed)
    monkeypatch.undo()
    assert index.index_file(indexed).read_bytes() == before
    # processed before the kill: its partitions no longer match its old row, as if something
    # else had written them, so its stages run again (only that trace's)
    assert _stale(indexed) == [f.stem]
    assert {t for t, _ in _run(indexed)} == {f.stem} and _stale(indexed) == []


def test_the_run_checker_sees_what_verdict_sees(indexed: DataPaths) -> None:
    # one Checker across a run: its prebuilt paths and its one stat per stored world give
    # the packed stats and verdicts of index.files / index.stats / index.verdict
    rows = index.read(indexed)
    check = index.Checker(indexed)
    keys = shells.settings_keys(Settings())
    trace = _files(indexed)[1].stem
    _alter("events")(indexed, trace)
    for f in _files(indexed):
        row = rows[f.stem]
        assert check.stats(row.trace, row.world) == index.stats(
            index.files(indexed, row.trace, row.world)
        )
        raw = os.path.abspath(f)
        want = index.verdict(indexed, row, raw, row.raw_key, keys)
        assert check.verdict(row, raw, row.raw_key, keys) == want
        assert want == (index.REDO if f.stem == trace else index.FRESH)
    assert check.stats("no-such-trace", "") == index.stats(
        index.files(indexed, "no-such-trace", "")
    )


def test_prune_takes_the_listed_files_as_there(indexed: DataPaths) -> None:
    gone, *kept = _files(indexed)
    gone.unlink()
    assert run.prune_vanished(indexed, [str(f) for f in kept]) == [gone.stem]
    assert not tables.partition_file(indexed.events, gone.stem).exists()
    assert all(tables.partition_file(indexed.events, f.stem).exists() for f in kept)


def test_the_raw_listing(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    for name in ("b.mcap", "..mcap", ".mcap", "a.txt", "c", ".complete"):
        (raw / name).write_bytes(b"")
    for name, bag in (("bag.v2", True), ("dir.mcap", True), ("plain", False), ("d.mcap", False)):
        (raw / name).mkdir()
        if bag:
            (raw / name / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    listed = run.raw_files(raw)
    got = [Path(p) for p in listed]
    assert all(isinstance(p, str) for p in listed) and got == sorted(got)
    # every folder is an input: a rosbag2 folder, or one whose reject says why it is not
    assert [p.name for p in got] == ["..mcap", "b.mcap", "bag.v2", "d.mcap", "dir.mcap", "plain"]
    # one stat each gives the ids trace_id gives: a folder's is its name, a file's its stem
    names, ids, sts = run._listing([*got, raw / "gone.v1.mcap", str(got[1])])
    files = [Path(f) for f in names]
    assert files == sorted({*got, raw / "gone.v1.mcap"})
    assert run.unique_traces(reversed(files)) == files
    odd = [*names, "raw/a.mcap", "raw/../b/c.mcap", "x.mcap", "raw/.", "raw/..", "raw/", "/x"]
    assert list(run._abspaths(odd)) == [os.path.abspath(f) for f in odd]
    assert ids == [trace_id(f) for f in files]
    assert ids[1:] == ["b", "bag.v2", "d.mcap", "dir.mcap", "gone.v1", "plain"]
    assert [st is None for st in sts] == [False] * 5 + [True, False]
    assert run.raw_files(tmp_path / "none") == []
