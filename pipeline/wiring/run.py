"""The local executor: the per-trace stages of many traces in a pool of worker processes.

A run first checks each trace against the processed index (pipeline.wiring.index: a few stats
per trace) and sends only the traces whose files changed to the workers, each running
pipeline.wiring.shells.trace_task; then it folds what changed into the compacted layer. It
also simulates a recipe's runs into raw/.
"""

from __future__ import annotations

import os
import stat
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import tables
from pipeline.core.errors import UsageError
from pipeline.core.lock import data_lock
from pipeline.core.manifest import Manifest
from pipeline.core.paths import DataPaths, safe_trace_id
from pipeline.core.workers import parallel_map
from pipeline.formats import compact
from pipeline.formats.db import PARTITIONED
from pipeline.model.datasets import Recipe, RunSpec, runs
from pipeline.wiring import index
from pipeline.wiring.shells import (
    STAGES,
    Settings,
    file_key,
    for_dataset,
    indexed,
    report_progress,
    settings_keys,
    simulate_task,
    trace_task,
)

if TYPE_CHECKING:
    from pipeline.stages.simulate import RoutePlanner

__all__ = [
    "STAGES",
    "Settings",
    "check_index",
    "compact_tables",
    "local_mapper",
    "process_traces",
    "prune_vanished",
    "raw_files",
    "say_compacted",
    "say_removed",
    "say_up_to_date",
    "simulate_dataset",
    "simulate_runs",
    "unique_traces",
]


def raw_files(raw: Path) -> list[str]:
    """The inputs of a raw folder, sorted: its .mcap files, its folders (rosbag2 folders, and
    any other folder: ingest says why it is not one) and its .db3 files (rosbag2's SQLite
    storage, which ingest names), as path strings, by os.scandir: an entry's type without a stat
    per file, the names sorted as strings (siblings sort as their names do), no Path per file
    (100,000 cost seconds). Hidden folders are not inputs."""
    if not raw.is_dir():
        return []
    names = []
    with os.scandir(raw) as it:
        for e in it:
            n = e.name
            log = (n.endswith(".mcap") and len(n) > 5) or (n.endswith(".db3") and len(n) > 4)
            if (log and e.is_file()) or (e.is_dir() and not n.startswith(".")):
                names.append(n)
    folder = os.path.join(raw, "")
    return [folder + n for n in sorted(names)]


def unique_traces(files: Iterable[Path | str]) -> list[Path]:
    """The files, sorted, each once; UsageError when two of them give one trace id (their
    outputs would overwrite each other's)."""
    return [Path(f) for f in _listing(files)[0]]


# one stat of each input, taken once a run holds the lock: it gives the trace id (a folder's is
# its name), tells prune_vanished the file is there and check_index its key
Listing = tuple[list[str], list[str], list[os.stat_result | None]]


def _listing(files: Iterable[Path | str]) -> Listing:
    """(the files' paths, sorted, each once; their trace ids; a stat of each, None for one that
    is not there); UsageError when two of them give one trace id. Plain strings: Path hashing,
    comparison and is_dir on 100,000 files cost seconds."""
    # path order (the parts compared in turn), as Path sorts
    order = sorted({os.fspath(f) for f in files}, key=lambda s: s.split(os.sep))
    out: list[str] = []
    ids: list[str] = []
    sts: list[os.stat_result | None] = []
    seen: dict[str, str] = {}
    for s in order:
        try:
            st: os.stat_result | None = os.stat(s)
        except OSError:
            st = None
        name = s.rstrip(os.sep).rpartition(os.sep)[2]
        dot = name.rfind(".")
        if st is None or not stat.S_ISDIR(st.st_mode):  # = trace_id(f): a file's stem
            name = name[:dot] if 0 < dot < len(name) - 1 else name
        t = safe_trace_id(name)
        other = seen.setdefault(t, s)
        if other != s:
            if Path(other).resolve() != Path(s).resolve():
                raise UsageError(
                    f"{other} and {s} both give trace id {t!r}: rename one "
                    "(their outputs would overwrite each other's)"
                )
            continue
        out.append(s)
        ids.append(t)
        sts.append(st)
    return out, ids, sts


def _sources(dp: DataPaths) -> dict[str, str | None]:
    """The input file of every trace with tables: from the compacted traces and rejects tables
    (one read per leaf, not one per trace) and, for the traces changed since the last compaction,
    from their partitions; without a compacted version, from every trace's partitions."""
    if compact.read_version(dp) is None:
        known = {p.stem for stage in STAGES for p in (dp.manifests / stage).glob("*.json")}
        return {t: _source(dp, t) for t in known}
    out: dict[str, str | None] = {}
    root = f"{dp.root}{os.sep}"
    for table in ("rejects", "traces"):  # a traces row names the file as a rejects row does
        for f in compact.table_files(dp, table):
            got = pq.read_table(f, columns=["trace", "file"])
            for t, name in zip(got["trace"].to_pylist(), got["file"].to_pylist(), strict=True):
                out[t] = name if os.path.isabs(name) else root + name  # = dp.root / name
    dirty = dp.compact / "dirty"
    for e in os.scandir(dirty) if dirty.is_dir() else ():
        t = e.name.removeprefix(".taken-")
        out[t] = _source(dp, t)
    return out


def _source(dp: DataPaths, trace: str) -> str | None:
    """The input file a trace's tables came from (as its traces or rejects row names it)."""
    for table in ("traces", "rejects"):
        part = tables.partition_file(getattr(dp, table), trace)
        if part.exists():
            try:
                name = str(pq.read_table(part, columns=["file"]).column("file")[0])
            except (OSError, pa.ArrowException, IndexError):
                continue
            return name if os.path.isabs(name) else str(dp.root / name)
    return None


def prune_vanished(dp: DataPaths, present: Iterable[str] = ()) -> list[str]:
    """Remove every table partition and manifest of the traces whose input file is gone, so
    that SQL, training and reports follow raw/; returns their ids. ``present``: paths (as
    str(path)) this run has just found there, taken as there without another stat."""
    gone: list[str] = []
    if not dp.manifests.exists():
        return gone
    there = set(present)
    for trace, src in sorted(_sources(dp).items()):
        if src is None or src in there or os.path.exists(src):
            continue
        for table in PARTITIONED:
            tables.remove_partition(getattr(dp, table), trace)
        for stage in STAGES:
            dp.manifest(stage, trace).unlink(missing_ok=True)
        gone.append(trace)
    return gone


def process_traces(
    dp: DataPaths,
    files: Iterable[Path | str],
    settings: Settings,
    jobs: int = 1,
    progress: bool = True,
) -> list[Manifest]:
    """Process many traces, ``jobs`` at a time, then fold what changed into the compacted layer;
    prints one progress line per trace to stderr.

    Holds the data root's lock (a concurrent run waits); first drops the tables of traces whose
    input file is gone. UsageError when two files give one trace id."""
    out: list[Manifest] = []
    settings = for_dataset(settings, dp)
    with data_lock(dp.root, "sitcost process"):
        listing = _listing(files)  # stat once the lock is held: a waiting run sees changes
        todo = listing[0]
        there = (f for f, st in zip(todo, listing[2], strict=True) if st is not None)
        gone = prune_vanished(dp, there)
        if progress:
            say_removed(gone, "file")
        rows, stale, redo = check_index(dp, todo, settings, gone, listing)
        if progress:
            say_up_to_date(len(todo), len(stale))
        t0 = time.perf_counter()
        work = [(dp, f, settings, f in redo) for f in stale]
        results = indexed(parallel_map(trace_task, work, jobs), rows)
        out.extend(report_progress(results, len(stale), t0, progress))
        index.write(dp, rows.values())
        compact_tables(dp, jobs, progress)
    return out


def check_index(
    dp: DataPaths,
    todo: Iterable[Path | str],
    settings: Settings,
    gone: Iterable[str] = (),
    listing: Listing | None = None,
) -> tuple[dict[str, index.Row], list[Path], set[Path]]:
    """(the processed index less the rows of the stale and the gone traces, the files of the
    stale traces, those of them whose stages must all run again): stale are those with no
    row, or whose raw file, settings or checked files changed (index.verdict). ``listing``:
    _listing(todo), when the caller has it."""
    rows = index.read(dp)
    for t in gone:
        rows.pop(t, None)
    files, ids, sts = listing if listing is not None else _listing(todo)
    keys = settings_keys(settings)
    stale: list[Path] = []
    redo: set[Path] = set()
    check = index.Checker(dp)
    for f, t, st, raw in zip(files, ids, sts, _abspaths(files), strict=True):
        if st is None:  # gone since it was listed: process_trace says so
            rows.pop(t, None)
            stale.append(Path(f))
            continue
        raw_key = (  # = file_key(f); a rosbag2 folder's lists its files
            file_key(Path(f)) if stat.S_ISDIR(st.st_mode) else f"{st.st_size}:{st.st_mtime_ns}"
        )
        got = check.verdict(rows.get(t), raw, raw_key, keys)
        if got != index.FRESH:
            rows.pop(t, None)
            stale.append(Path(f))
        if got == index.REDO:
            redo.add(stale[-1])
    return rows, stale, redo


def _abspaths(paths: list[str]) -> Iterator[str]:
    """os.path.abspath of each path, its folder's made once (100,000 files of one folder)."""
    folders: dict[str, str] = {}
    for p in paths:
        head, _, name = p.rpartition(os.sep)
        if not head or name in ("", ".", ".."):
            yield os.path.abspath(p)
            continue
        d = folders.get(head)
        if d is None:
            d = folders[head] = os.path.join(os.path.abspath(head), "")
        yield d + name


# ------------------------------------------------------------------------------ compaction
def local_mapper(jobs: int) -> compact.Mapper:
    def mapper(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
        return list(parallel_map(fn, items, jobs))

    return mapper


def compact_tables(
    dp: DataPaths, jobs: int = 1, progress: bool = True, mapper: compact.Mapper | None = None
) -> compact.Result:
    """pipeline.formats.compact.compact with the segment writes on ``jobs`` local processes
    (or ``mapper``); one line on stderr when it committed a version."""
    res = compact.compact(dp, mapper=mapper or local_mapper(jobs))
    if progress:
        say_compacted(res)
    return res


def say_removed(gone: list[str], what: str) -> None:
    """One stderr line for the traces whose input (a ``what``) is gone, if any."""
    if gone:
        more = " ..." if len(gone) > 5 else ""
        _say(
            f"removed the tables of {len(gone)} traces whose {what} is gone: "
            f"{', '.join(gone[:5])}{more}"
        )


def say_up_to_date(inputs: int, stale: int) -> None:
    """One stderr line for the traces the processed index found up to date, if any."""
    if stale < inputs:
        _say(f"{inputs - stale} traces up to date (processed index), {stale} to check")


def say_compacted(res: compact.Result) -> None:
    """One stderr line when a compaction committed a version."""
    if res.version is not None:
        _say(
            f"compacted {res.changed} changed traces: version {res.version}, "
            f"{res.leaves_written} leaves, {res.segments_written} segments written"
        )


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def simulate_runs(
    todo: list[RunSpec], raw_dir: Path, jobs: int = 1, plan_route: RoutePlanner | None = None
) -> list[Path]:
    """Simulate runs into raw_dir (each leg planned by plan_route; default shortest path)."""
    raw_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    work = [(r, raw_dir, plan_route) for r in todo]
    for i, (trace, _) in enumerate(parallel_map(simulate_task, work, jobs), 1):
        rate = i / max(time.perf_counter() - t0, 1e-9)
        print(
            f"[{i}/{len(work)}] simulated {trace} ({rate:.1f} traces/s, "
            f"ETA {(len(work) - i) / rate:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    return [raw_dir / r.raw_name() for r in todo]


def simulate_dataset(
    recipe: Recipe,
    raw_dir: Path,
    traces: list[str] | None = None,
    jobs: int = 1,
    force: bool = False,
) -> list[Path]:
    """Simulate a recipe's runs (or the named ones) into raw_dir, skipping traces that exist."""
    todo = [r for r in runs(recipe) if traces is None or r.trace in traces]
    if not force:
        todo = [r for r in todo if not (raw_dir / r.raw_name()).exists()]
    return simulate_runs(todo, raw_dir, jobs)
