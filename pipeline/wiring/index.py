"""The processed index: what the per-trace stages last left for each trace, so that a run
checks an unchanged trace by a few stats instead of reading its manifests and partitions.

``<root>/manifests/processed.parquet`` (replaced atomically, whole), one row per trace that
``shells.process_trace`` left at a fixed point (a second call would do nothing): its raw file's
path and key, the three stages' settings keys, the stored world its later stages read, and the
(size, mtime_ns) of every file process_trace decides from: its three manifests, its partitions
and that world. Paths are relative to the data root (POSIX separators; a raw file outside it
stays absolute), and no inode is kept: a root copied with its times (``cp -a``) or moved is up
to date where it lands, and its index the same bytes. A trace is up to date when all of these
are what the row says; anything else (a changed raw file or setting, a removed or altered
partition, manifest or world, no row) sends it through process_trace, which decides as before; a manifest or
partition rewritten by anything but its stages makes them all run again. Traces that are no
fixed point get no row: a rejection for a vanished input (no key), a run that raised, a trace
whose world is missing or altered (it is retried every run, as without the index).
"""

from __future__ import annotations

import hashlib
import os
import struct
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core.atomic import write_atomic
from pipeline.core.paths import DataPaths
from pipeline.core.store import Stat
from pipeline.core.tables import PART

FORMAT = "3"
# the partitions process_trace decides from (shells._OUTPUTS: it reruns a stage whose are gone)
TABLES = ("traces", "steps", "beliefs", "viterbi", "events", "health")
STAGES = ("ingest", "viterbi", "traversals")
_MISSING = (-1, -1)
_SCHEMA = pa.schema(
    [
        ("trace", pa.string()),
        ("raw", pa.string()),
        ("raw_key", pa.string()),
        ("settings", pa.string()),
        ("world", pa.string()),
        ("stats", pa.binary()),
    ]
)


class Row(NamedTuple):  # a tuple: 100,000 of them are made in a blink, a dataclass's are not
    trace: str
    raw: str  # the input file's path: relative to the data root inside it, else absolute
    raw_key: str  # shells.file_key of it
    settings: str  # the stages' settings keys
    world: str  # the stored world file the later stages read, relative to the root; "" for none
    stats: bytes  # (size, mtime_ns) of files(), packed


def index_file(dp: DataPaths) -> Path:
    return dp.manifests / "processed.parquet"


def world_file(world_hash: str) -> str:
    """The Row.world of a stored world: its file relative to the data root."""
    return f"worlds/{world_hash}.yaml"


class Root:
    """A data root's path prefixes, made once: stored paths are relative to them."""

    def __init__(self, dp: DataPaths) -> None:
        self.dir = os.path.join(str(dp.root), "")
        # a path as listed (abspath) or resolved: both name files inside the root
        prefixes = {
            os.path.join(p, "") for p in (os.path.abspath(dp.root), os.path.realpath(dp.root))
        }
        self._prefixes = sorted(prefixes, key=len, reverse=True)

    def relative(self, path: str) -> str:
        """An absolute path as an index stores it: relative to the root (POSIX separators)
        when inside it, else unchanged."""
        for p in self._prefixes:
            if path.startswith(p) and len(path) > len(p):
                return path[len(p) :].replace(os.sep, "/")
        return path

    def full(self, stored: str) -> str:
        """A stored path as a file name: joined to the root when relative."""
        return stored if os.path.isabs(stored) else self.dir + stored.replace("/", os.sep)


def files(dp: DataPaths, trace: str, world: str) -> list[str]:
    """The files whose state process_trace decides from, in a fixed order (``world``: as
    Row.world stores it)."""
    root = str(dp.root)
    out = [f"{root}/manifests/{s}/{trace}.json" for s in STAGES]
    out += [f"{root}/{t}/trace={trace}/{PART}" for t in TABLES]
    if world:
        out.append(Root(dp).full(world))
    return out


_PACK = struct.Struct("<2q").pack
_MISSING_PACKED = _PACK(*_MISSING)
_FAULT_PACKED = _PACK(-2, -2)


def _stat(path: str) -> bytes:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return _MISSING_PACKED
    except OSError:
        return _FAULT_PACKED
    return _PACK(st.st_size, st.st_mtime_ns)


def stats(paths: Sequence[str]) -> bytes:
    """(size, mtime_ns) of each path, packed; (-1, -1) for a missing one. Another fault (a
    folder in the way, no permission) gives (-2, -2): never equal to what was seen."""
    return b"".join(map(_stat, paths))


FRESH, CHECK, REDO = "fresh", "check", "redo"


def verdict(dp: DataPaths, row: Row | None, raw: str, raw_key: str, settings: str) -> str:
    """``raw``: the input's absolute path. FRESH: the trace's files are as the row saw them (process_trace would do nothing).
    REDO: one of its manifests or partitions is there, as it was, but with another size or
    mtime: written by something other than its stages, so they all run again (process_trace
    alone checks only that they are there). CHECK: anything else; process_trace decides."""
    return Checker(dp).verdict(row, raw, raw_key, settings)


class Checker:
    """verdict for many traces of one data root in one run: the paths are built from prefixes
    made once, and a stored world (shared by many traces) is looked at once."""

    def __init__(self, dp: DataPaths) -> None:
        root = str(dp.root)
        self.root = Root(dp)
        # (before, after) the trace id: no str.format, a root may hold braces
        self._names = [(f"{root}/manifests/{s}/", ".json") for s in STAGES]
        self._names += [(f"{root}/{t}/trace=", f"/{PART}") for t in TABLES]
        self._worlds: dict[str, bytes] = {}

    def stats(self, trace: str, world: str) -> bytes:
        """stats(files(dp, trace, world))."""
        own = b"".join([_stat(a + trace + b) for a, b in self._names])
        if not world:
            return own
        w = self._worlds.get(world)
        if w is None:
            w = self._worlds[world] = _stat(self.root.full(world))
        return own + w

    def _relative(self, raw: str) -> str:
        return self.root.relative(raw)

    def verdict(self, row: Row | None, raw: str, raw_key: str, settings: str) -> str:
        """verdict(dp, row, raw, raw_key, settings)."""
        if row is None or row.raw != self._relative(raw):
            return CHECK
        now = self.stats(row.trace, row.world)
        if row.stats == now:
            return FRESH if row.settings == settings and row.raw_key == raw_key else CHECK
        n = 2 * (len(STAGES) + len(TABLES))  # the trace's own files, before the world's
        was = struct.unpack(f"<{n}q", row.stats[: 8 * n])
        got = struct.unpack(f"<{n}q", now[: 8 * n])
        for i in range(0, n, 2):
            if min(was[i], got[i]) >= 0 and was[i : i + 2] != got[i : i + 2]:
                return REDO
        return CHECK


# ------------------------------------------------------------------------------ on a store
INDEX_NAME = "manifests/processed.parquet"


def manifest_names(trace: str) -> list[str]:
    """The names of a trace's stage manifests on an object-store root, in stage order."""
    return [f"manifests/{s}/{trace}.json" for s in STAGES]


def object_names(trace: str, world: str) -> list[str]:
    """:func:`files` on an object-store root: the objects' names, relative to it."""
    out = manifest_names(trace)
    out += [f"{t}/trace={trace}/{PART}" for t in TABLES]
    return [*out, world] if world else out


def object_stat(st: Stat | None) -> bytes:
    """An object's (size, ETag) packed as a file's (size, mtime_ns) is: the tag as 60 bits of
    its SHA-256; (-1, -1) for no object."""
    if st is None:
        return _MISSING_PACKED
    return _PACK(st.size, int(hashlib.sha256(st.tag.encode()).hexdigest()[:15], 16))


class StoreChecker(Checker):
    """verdict on an object-store root, from one listing of it (name -> Stat): a row's raw
    name is relative to the root (``raw/a.mcap``) and its stats are the objects' (size, ETag)."""

    def __init__(self, listing: Mapping[str, Stat]) -> None:
        self.listing = listing

    def _relative(self, raw: str) -> str:
        return raw

    def stats(self, trace: str, world: str) -> bytes:
        """The packed object_stat of object_names(trace, world) in the listing."""
        get = self.listing.get
        return b"".join([object_stat(get(n)) for n in object_names(trace, world)])


def read(dp: DataPaths) -> dict[str, Row]:
    """The index by trace; empty when there is none, or one of another format or unreadable
    (then every trace is checked the slow way, and the index rewritten)."""
    path = index_file(dp)
    if not path.exists():
        return {}
    try:
        data = path.read_bytes()
    except OSError as exc:
        print(f"{path}: unreadable processed index, ignored ({exc})", file=sys.stderr)
        return {}
    return parse(data, str(path))


def parse(data: bytes, where: str) -> dict[str, Row]:
    """The rows of an index file's bytes (read names it ``where``); empty as read says."""
    try:
        pf = pq.ParquetFile(pa.BufferReader(data))
        meta = pf.schema_arrow.metadata or {}
        if meta.get(b"sitcost_index") != FORMAT.encode():
            return {}
        t = pf.read()
        if t.schema.remove_metadata() != _SCHEMA:
            return {}
    except (OSError, pa.ArrowException) as exc:
        print(f"{where}: unreadable processed index, ignored ({exc})", file=sys.stderr)
        return {}
    cols = [t.column(name).to_pylist() for name in _SCHEMA.names]
    return {r[0]: r for r in map(Row._make, zip(*cols, strict=True))}


def encode(rows: Iterable[Row]) -> bytes:
    """The index file of these rows (sorted by trace: the same rows, the same bytes)."""
    ordered = sorted(rows, key=lambda r: r.trace)
    cols = list(zip(*ordered, strict=True)) or [()] * len(_SCHEMA)  # rows -> columns
    table = pa.table(
        {name: list(c) for name, c in zip(_SCHEMA.names, cols, strict=True)}, schema=_SCHEMA
    ).replace_schema_metadata({"sitcost_index": FORMAT})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    data: bytes = sink.getvalue().to_pybytes()
    return data


def write(dp: DataPaths, rows: Iterable[Row]) -> None:
    """Replace the index with these rows (:func:`encode`)."""
    write_atomic(index_file(dp), encode(rows))
