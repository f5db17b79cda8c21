"""The compacted layer: the tables that SQL views, training, reports and studies read.

The staging layer (one partition per trace and table, pipeline.core.tables) is what makes a new
trace cost only its own work; reading it whole means opening seven files per trace. The
compacted layer holds the same rows in few files, under ``<root>/compact/``:

    current.json                  the version pointer, replaced atomically: the commit
    <table>/<sha256>.parquet      one immutable segment per leaf and table, named by its content
    index/<sha256>.json           the sorted trace ids of one leaf
    dirty/<trace>                 traces whose staging changed since the last commit
    .lock                         held by the one compaction at a time

Leaves cut a trie over trace ids (each id read as id + NUL): a node is a leaf when it holds at
most ``leaf_traces`` traces and its parent more. The cut depends on the set of ids alone, so the
same staging gives the same segments whatever the history, and adding, changing or removing a
trace rewrites only the leaves on its path (at most ``leaf_traces`` + the changed traces), never
a whole table. Segment rows: the declared columns, ``trace``, and a TIMESTAMP(ns, UTC) twin
``<x>_utc`` of every int64 ``<x>_ns`` column; sorted by trace (staging order within a trace), in
row groups of ROW_GROUP rows whose statistics let a one-trace filter skip the others.

The version pointer and what it lists are read by pipeline.formats.versions (no Parquet
library: what a reader needs to open the views). A compaction writes its new segments first and replaces current.json last: killed before that,
it leaves the previous version whole and the dirty marks in place (the next one redoes the
work). Files that neither the current nor the previous version lists are removed after a commit,
so a reader that opened the previous version a moment ago still finds its files.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import duckdb
import orjson
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.core import tables
from pipeline.core.atomic import write_atomic
from pipeline.core.errors import SchemaError
from pipeline.core.paths import DataPaths
from pipeline.formats.versions import FORMAT as FORMAT
from pipeline.formats.versions import TABLES as TABLES
from pipeline.formats.versions import Leaf as Leaf
from pipeline.formats.versions import Version as Version
from pipeline.formats.versions import current_file as current_file
from pipeline.formats.versions import pending as pending
from pipeline.formats.versions import read_version as read_version
from pipeline.formats.versions import table_files as table_files

LEAF_TRACES = 2000
ROW_GROUP = 65536
_END = "\0"
_TAKEN = ".taken-"

Mapper = Callable[[Callable[[Any], Any], list[Any]], list[Any]]


def utc_columns(table: str) -> dict[str, str]:
    """The TIMESTAMP twins of a table: ``<x>_ns`` (int64, Unix UTC ns) -> ``<x>_utc``."""
    return {
        f.name: f.name.removesuffix("_ns") + "_utc"
        for f in tables.schema(table)
        if f.name.endswith("_ns") and f.type == pa.int64()
    }


def segment_schema(table: str) -> pa.Schema:
    """A compacted table's schema: declared columns, ``trace``, then the ``*_utc`` twins."""
    fields = [*tables.schema(table), pa.field("trace", pa.string())]
    fields += [pa.field(u, pa.timestamp("ns", tz="UTC")) for u in utc_columns(table).values()]
    return pa.schema(fields)


def traces(dp: DataPaths) -> list[str]:
    """Every trace id of the committed version, sorted (from the leaf indexes)."""
    v = read_version(dp)
    if v is None:
        return []
    return sorted(t for lf in v.leaves.values() for t in _index(dp, lf.index))


def leaves(dp: DataPaths) -> list[tuple[dict[str, Path], list[str]]]:
    """The committed version's leaves in trace order: (table -> segment file, sorted trace ids)."""
    v = read_version(dp)
    if v is None:
        return []
    return [
        ({t: dp.compact / f for t, f in lf.files.items()}, _index(dp, lf.index))
        for _, lf in sorted(v.leaves.items())
    ]


def read_rows(files: dict[str, Path], table: str, traces: Sequence[str]) -> pa.Table:
    """The rows of some traces of one leaf (declared columns and ``trace``), in segment order;
    row-group statistics skip the groups of the other traces."""
    keep = [*tables.schema(table).names, "trace"]
    if table not in files:
        return segment_schema(table).empty_table().select(keep)
    want = pc.field("trace").isin(pa.array(list(traces), pa.string()))
    return pq.read_table(files[table], columns=keep, filters=want)


def _index(dp: DataPaths, rel: str) -> list[str]:
    out: list[str] = orjson.loads((dp.compact / rel).read_bytes())
    return out


# ------------------------------------------------------------------------------ segments
def _staging_rows(table: str, files: list[Path]) -> pa.Table:
    """The rows of staging partitions, in file order, with ``trace`` and the ``*_utc`` twins.

    One DuckDB scan of all the files: a tenth of the time of opening each with pyarrow.
    """
    sql = (
        "select * from read_parquet($files, hive_partitioning = true, "
        "hive_types = {'trace': varchar})"
    )
    con = duckdb.connect(":memory:")
    try:
        got = con.sql(sql, params={"files": [str(f) for f in files]}).to_arrow_table()
    except duckdb.Error as exc:
        raise SchemaError(
            f"{files[0].parent.parent}: cannot read staging partitions ({exc})"
        ) from exc
    finally:
        con.close()
    declared = tables.schema(table)
    if got.column_names != [*declared.names, "trace"]:
        raise SchemaError(
            f"{files[0].parent.parent}: columns {got.column_names} differ from {table}"
        )
    out = got.cast(pa.schema([*declared, pa.field("trace", pa.string())]))
    for ns, utc in utc_columns(table).items():
        out = out.append_column(utc, out[ns].cast(pa.timestamp("ns", tz="UTC")))
    return out


@dataclass(frozen=True)
class SegmentTask:
    """Write one leaf's segment of one table: the rows of ``keep`` from the old segments
    ``old`` (paths relative to compact/) and of ``fresh`` from staging."""

    root: Path
    table: str
    keep: tuple[str, ...]
    old: tuple[str, ...]
    fresh: tuple[str, ...]


def write_segment(task: SegmentTask) -> tuple[str, int] | None:
    """Run a SegmentTask: (path relative to compact/, rows), or None when it has no rows.

    The file is named by the SHA-256 of its bytes, so equal contents share one file.
    """
    dp = DataPaths(task.root)
    parts: list[pa.Table] = []
    keep = pa.array(task.keep, pa.string())
    for rel in task.old:
        got = pq.read_table(dp.compact / rel)
        mask = pc.is_in(got["trace"], value_set=keep)
        if not pc.all(mask).as_py():  # (adding a trace to a leaf keeps all its old rows)
            got = got.filter(mask)
        parts.append(got.cast(segment_schema(task.table)))
    staged = [tables.partition_file(dp.root / task.table, t) for t in task.fresh]
    staged = [f for f in staged if f.exists()]
    if staged:
        parts.append(_staging_rows(task.table, staged))
    parts = [p for p in parts if p.num_rows]
    if not parts:
        return None
    whole = _by_trace(parts, pa.array(sorted({*task.keep, *task.fresh}), pa.string()))
    sink = pa.BufferOutputStream()
    # No ARROW:schema footer: its list child names depend on who read the rows (pyarrow or
    # DuckDB), and the Parquet logical types already say all (int8, UTC timestamps).
    pq.write_table(
        whole.cast(segment_schema(task.table)).combine_chunks(),
        sink,
        compression="zstd",
        row_group_size=ROW_GROUP,
        store_schema=False,
    )
    data = sink.getvalue().to_pybytes()
    rel = f"{task.table}/{hashlib.sha256(data).hexdigest()[:32]}.parquet"
    if not (dp.compact / rel).exists():
        write_atomic(dp.compact / rel, data)
    return rel, whole.num_rows


def _by_trace(parts: list[pa.Table], ids: pa.Array) -> pa.Table:
    """The parts' rows stably sorted by trace (``ids``: every trace, sorted). A trace's rows are
    in one part; when each part is sorted already (old segments are; staging rows come in the
    sorted order of their files) its runs of one trace are merged as slices, with no sort."""
    runs: list[tuple[int, int, int, int]] = []  # (rank of the trace, part, offset, length)
    for k, part in enumerate(parts):
        rank = pc.index_in(part["trace"], value_set=ids).to_numpy(zero_copy_only=False)
        if len(rank) > 1 and bool((rank[1:] < rank[:-1]).any()):
            whole = pa.concat_tables(parts)  # not sorted: sort on the ranks (stable)
            r = pc.index_in(whole["trace"], value_set=ids)
            return whole.take(pc.sort_indices(pa.table({"r": r}), [("r", "ascending")]))
        starts = [0, *(i + 1 for i in (rank[1:] != rank[:-1]).nonzero()[0].tolist())]
        ends = [*starts[1:], len(rank)]
        runs += [(int(rank[a]), k, a, b - a) for a, b in zip(starts, ends, strict=True)]
    runs.sort()
    return pa.concat_tables([parts[k].slice(a, n) for _, k, a, n in runs])


def _write_index(dp: DataPaths, members: Sequence[str]) -> str:
    data = orjson.dumps(sorted(members))
    rel = f"index/{hashlib.sha256(data).hexdigest()[:32]}.json"
    if not (dp.compact / rel).exists():
        write_atomic(dp.compact / rel, data)
    return rel


# ------------------------------------------------------------------------------ the trie cut
def _key(trace: str) -> str:
    return trace + _END


def _leaf_of(leaves: dict[str, Leaf], key: str) -> str | None:
    for i in range(len(key), -1, -1):
        if key[:i] in leaves:
            return key[:i]
    return None


def cut(
    loose: list[str],
    solid: dict[str, int],
    limit: int,
    need: list[str],
    prefix: str = "",
) -> Iterator[tuple[str, list[str] | None]]:
    """The canonical leaves under ``prefix``: (prefix, its trace keys) for a leaf to write,
    (prefix, None) for an old leaf kept as it is.

    ``loose``: the trace keys under ``prefix`` known one by one; ``solid``: the old leaves under
    ``prefix`` not loaded (prefix -> traces). A node with at most ``limit`` traces is a leaf.
    Old leaves that must be loaded first (merged into a leaf, or split) are added to ``need``;
    the leaves yielded are then incomplete.
    """
    n = len(loose) + sum(solid.values())
    if n == 0:
        return
    if n <= limit:
        if not loose and list(solid) == [prefix]:
            yield prefix, None
        elif solid:
            need.extend(solid)
        else:
            yield prefix, sorted(loose)
        return
    depth = len(prefix)
    children: dict[str, tuple[list[str], dict[str, int]]] = {}
    for k in loose:
        children.setdefault(k[: depth + 1], ([], {}))[0].append(k)
    for q, c in solid.items():
        if len(q) <= depth:  # an old leaf that now holds too many: split it
            need.append(q)
            continue
        children.setdefault(q[: depth + 1], ([], {}))[1][q] = c
    for child in sorted(children):
        yield from cut(*children[child], limit, need, child)


# ------------------------------------------------------------------------------ compaction
@contextmanager
def _locked(dp: DataPaths) -> Iterator[None]:
    dp.compact.mkdir(parents=True, exist_ok=True)
    with open(dp.compact / ".lock", "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _take_marks(dp: DataPaths) -> tuple[set[str], list[Path]]:
    """The dirty traces, their marks renamed to .taken-<trace> (a write after this makes a new
    mark); marks taken by a compaction that was killed count too."""
    d = dp.compact / "dirty"
    if not d.is_dir():
        return set(), []
    taken: list[Path] = []
    for e in sorted(os.scandir(d), key=lambda e: e.name):
        if e.name.startswith(_TAKEN):
            taken.append(Path(e.path))
        elif not e.name.startswith("."):
            dst = d / f"{_TAKEN}{e.name}"
            os.replace(e.path, dst)
            taken.append(dst)
    return {p.name.removeprefix(_TAKEN) for p in taken}, taken


def _staged(dp: DataPaths) -> set[str]:
    """Every trace with a staging partition in any table (lists every table's folder)."""
    out: set[str] = set()
    for table in TABLES:
        folder = dp.root / table
        if folder.is_dir():
            out.update(
                e.name.removeprefix("trace=")
                for e in os.scandir(folder)
                if e.name.startswith("trace=")
            )
    return out


def _present(dp: DataPaths, trace: str) -> bool:
    return any(tables.partition_file(dp.root / t, trace).exists() for t in TABLES)


def _local_map(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
    return [fn(x) for x in items]


@dataclass(frozen=True)
class Result:
    """What one compaction did: the version committed (None: nothing to do), the traces that
    changed, the leaves and segments it rewrote."""

    version: int | None
    changed: int
    leaves_written: int
    segments_written: int


def compact(
    dp: DataPaths,
    *,
    leaf_traces: int | None = None,
    full: bool = False,
    mapper: Mapper = _local_map,
) -> Result:
    """Fold the staging changes since the last commit into a new version of the compacted layer.

    ``full`` (and a first compaction, or a ``leaf_traces`` other than the current version's;
    default: the current version's, else LEAF_TRACES) takes every staging trace as changed.
    ``mapper(fn, items)`` runs the segment writes (default: here, one after another; a Dask
    client's map on a cluster).
    """
    with _locked(dp):
        cur = read_version(dp)
        if leaf_traces is None:
            leaf_traces = cur.leaf_traces if cur is not None else LEAF_TRACES
        dirty, taken = _take_marks(dp)
        rebuild = full or cur is None or cur.leaf_traces != leaf_traces
        if rebuild:
            dirty |= _staged(dp)
            if cur is not None:
                dirty |= {t for lf in cur.leaves.values() for t in _index(dp, lf.index)}
        if not dirty and cur is not None:
            return Result(None, 0, 0, 0)
        old = {} if rebuild or cur is None else dict(cur.leaves)
        plan = _plan(dp, old, dirty, leaf_traces)
        tasks: list[SegmentTask] = []
        where: list[tuple[str, str]] = []
        for prefix, members in plan.write:
            keys = set(members)
            fresh = tuple(sorted(t for t in keys if t in dirty))
            keep = tuple(sorted(keys - set(fresh)))
            olds = [
                q for q in plan.loaded if keep and (q.startswith(prefix) or prefix.startswith(q))
            ]
            for table in TABLES:
                old_files = tuple(old[q].files[table] for q in olds if table in old[q].files)
                tasks.append(SegmentTask(dp.root, table, keep, old_files, fresh))
                where.append((prefix, table))
        results = mapper(write_segment, tasks)
        leaves = {q: old[q] for q in plan.kept}
        files: dict[str, dict[str, str]] = {p: {} for p, _ in plan.write}
        for (prefix, table), res in zip(where, results, strict=True):
            if res is not None:
                files[prefix][table] = res[0]
        for prefix, members in plan.write:
            leaves[prefix] = Leaf(len(members), _write_index(dp, members), files[prefix])
        number = (cur.number if cur is not None else 0) + 1
        new = Version(number, leaf_traces, leaves)
        previous = (cur.listed() if cur is not None else set()) - new.listed()
        new = Version(number, leaf_traces, leaves, tuple(sorted(previous)))
        write_atomic(current_file(dp), new.to_json())
        for p in taken:
            p.unlink(missing_ok=True)
        _collect(dp, new)
        return Result(number, len(dirty), len(plan.write), sum(r is not None for r in results))


@dataclass(frozen=True)
class _Plan:
    write: list[tuple[str, list[str]]]  # new leaves: prefix, sorted trace ids
    kept: list[str]  # old leaves kept as they are
    loaded: list[str]  # old leaves whose traces were read (sources of the writes)


def _plan(dp: DataPaths, old: dict[str, Leaf], dirty: set[str], limit: int) -> _Plan:
    members: dict[str, set[str]] = {}  # loaded old leaves -> their traces after the changes
    before: dict[str, frozenset[str]] = {}  # loaded old leaves -> their traces as committed
    orphans: set[str] = set()  # present traces under no old leaf

    def load(q: str) -> None:
        if q not in members:
            before[q] = frozenset(_index(dp, old[q].index))
            members[q] = set(before[q])

    for t in sorted(dirty):
        q = _leaf_of(old, _key(t))
        if q is not None:
            load(q)
    for t in sorted(dirty):
        q = _leaf_of(old, _key(t))
        here = _present(dp, t)
        if q is not None:
            (members[q].add if here else members[q].discard)(t)
        elif here:
            orphans.add(t)
    while True:
        loose = [_key(t) for t in orphans] + [_key(t) for ms in members.values() for t in ms]
        solid = {q: lf.traces for q, lf in old.items() if q not in members}
        need: list[str] = []
        leaves = list(cut(sorted(loose), solid, max(1, limit), need))
        if not need:
            break
        for q in need:
            load(q)
    write: list[tuple[str, list[str]]] = []
    kept: list[str] = []
    for prefix, keys in leaves:
        if keys is None:
            kept.append(prefix)
            continue
        ids = [k.removesuffix(_END) for k in keys]
        unchanged = prefix in old and prefix in members and not (set(ids) & dirty)
        if unchanged and set(ids) == before[prefix]:  # as committed: a removal is a change
            kept.append(prefix)
        else:
            write.append((prefix, ids))
    return _Plan(write, kept, sorted(members))


def _collect(dp: DataPaths, v: Version) -> None:
    """Remove files of the compacted layer that neither this version nor the previous lists,
    and temporary files of killed writers (the lock is held: no writer is running)."""
    keep = v.listed() | set(v.previous)
    for sub in (*TABLES, "index"):
        folder = dp.compact / sub
        if not folder.is_dir():
            continue
        for e in os.scandir(folder):
            if f"{sub}/{e.name}" not in keep:
                os.unlink(e.path)
