"""The per-trace stages of one trace on an object-store data root (``s3://bucket/prefix``).

A worker that shares no file system with the others runs :func:`remote_trace_task`: it makes a
scratch data root (a temporary folder), fetches what the trace's stages read from the store by
name (the raw object, or a rosbag2 folder's objects; the trace's manifests and partitions; the
stored worlds; the root's rosbag.yaml), runs ``shells.run_trace`` there unchanged, and PUTs back
what changed: the trace's dirty mark first, then its partitions and worlds, then deletes the
objects of that trace its stages removed, and its manifests last. A run killed at any point
leaves no manifest for unfinished work, so the next run redoes it. The scratch root is removed.

An object's raw key is ``etag:<size>:<ETag>`` (a rosbag2 folder's: ``<name>:<size>:<ETag>`` of
each file in it), in place of a local file's size and mtime: it changes whenever the bytes do.
A root copied from another storage (a disk, or a multipart upload) has manifests keyed on the
other raw key: :func:`rekeyed` finds a trace whose ingest recorded the MD5 that its objects'
ETags are (a single-part object's ETag is its MD5), whose manifests are otherwise what its
stages would leave, and gives them this storage's raw key instead of running its stages.
"""

from __future__ import annotations

import hashlib
import posixpath
import re
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import replace
from functools import cache
from pathlib import Path

from pipeline.core.errors import SchemaError
from pipeline.core.manifest import Manifest, manifest_bytes, parse_manifest
from pipeline.core.paths import DataPaths, safe_trace_id
from pipeline.core.store import Stat, Store
from pipeline.core.transfer import delete_many, fetch_many, read_many, write_many
from pipeline.formats.db import PARTITIONED
from pipeline.formats.rosbag.config import CONFIG_NAME
from pipeline.wiring import index
from pipeline.wiring.shells import OUTPUTS, STAGES, Result, Settings, run_trace, settings_keys

__all__ = [
    "RAW",
    "for_store",
    "object_digest",
    "object_key",
    "raw_inputs",
    "rekey_store",
    "rekeyed",
    "remote_trace_task",
    "task_listing",
    "trace_objects",
    "trace_of",
]

RAW = "raw/"
_PART = "part-0.parquet"


def trace_of(raw_name: str, folder: bool) -> str:
    """The trace id of a raw input named ``raw/<name>`` (a file's stem; a folder's name)."""
    name = raw_name.removeprefix(RAW).rstrip("/")
    dot = name.rfind(".")
    if not folder and 0 < dot < len(name) - 1:
        name = name[:dot]
    return safe_trace_id(name)


def raw_inputs(listing: dict[str, Stat]) -> dict[str, dict[str, Stat]]:
    """The inputs under ``raw/`` of a root's listing, as local raw folders have them: each
    ``.mcap`` or ``.db3`` object directly in it, and each folder (a rosbag2 folder; ingest says
    why another is not one) but hidden ones -> {object name: Stat} of its objects; sorted."""
    out: dict[str, dict[str, Stat]] = {}
    for name, st in listing.items():
        if not name.startswith(RAW):
            continue
        head, sep, _ = name[len(RAW) :].partition("/")
        if sep:
            if not head.startswith("."):
                out.setdefault(RAW + head, {})[name] = st
        elif (head.endswith(".mcap") and len(head) > 5) or (
            head.endswith(".db3") and len(head) > 4
        ):
            out[name] = {name: st}
    return dict(sorted(out.items()))


def object_key(raw_name: str, objects: dict[str, Stat]) -> str:
    """The raw key of an input: ``etag:<size>:<ETag>`` of an object; for a folder, each file
    directly in it as ``<name>:<size>:<ETag>``, joined by commas (as shells.file_key lists a
    local folder's)."""
    if list(objects) == [raw_name]:
        st = objects[raw_name]
        return f"etag:{st.size}:{st.tag}"
    prefix = raw_name.rstrip("/") + "/"
    direct = sorted(
        (n[len(prefix) :], st) for n, st in objects.items() if "/" not in n[len(prefix) :]
    )
    return ",".join(f"{n}:{st.size}:{st.tag}" for n, st in direct)


_MD5 = re.compile(r"[0-9a-f]{32}")


def object_digest(raw_name: str, objects: dict[str, Stat]) -> str | None:
    """The content digest of an input (shells.raw_digest) its objects' ETags give, or None
    when one is no MD5 (a multipart upload's ``<md5 of the parts' md5s>-<parts>``)."""
    if list(objects) == [raw_name]:
        tag = objects[raw_name].tag.lower()
        return tag if _MD5.fullmatch(tag) else None
    prefix = raw_name.rstrip("/") + "/"
    direct = sorted(
        (n[len(prefix) :], st.tag.lower())
        for n, st in objects.items()
        if "/" not in n[len(prefix) :]
    )
    if not all(_MD5.fullmatch(tag) for _, tag in direct):
        return None
    return ",".join(f"{n}:{tag}" for n, tag in direct)


def rekeyed(
    trace: str,
    raw_name: str,
    objects: dict[str, Stat],
    manifests: Mapping[str, Manifest],
    settings: Settings,
    listing: Mapping[str, Stat],
) -> tuple[index.Row, dict[str, Manifest]] | None:
    """A trace copied from another storage, up to date but for its raw key: (its index row,
    stats empty; its manifests by name, keyed on this storage's raw key), or None when it is
    not one (its stages decide). It is one when its ingest manifest recorded the digest its
    objects' ETags give (object_digest), every manifest of it is keyed on one other raw key,
    and with this one in its place they are what shells.process_trace would leave with these
    ``settings``: each stage's key as it makes it, the outputs of each usable stage and the
    stored world its later stages read there (``listing``), a fixed point as index_row takes
    it. ``manifests``: the trace's manifest objects by name (those that exist)."""
    names = index.manifest_names(trace)
    first = manifests.get(names[0])
    digest = object_digest(raw_name, objects)
    tail = f"|{settings.key('ingest')}"
    if first is None or digest is None or first.digest != digest or not first.key.endswith(tail):
        return None
    old, new = first.key[: -len(tail)], object_key(raw_name, objects)
    if old == new or not all(m.key.startswith(f"{old}|") for m in manifests.values()):
        return None
    out = {n: replace(m, key=new + m.key[len(old) :]) for n, m in manifests.items()}
    world, key, m = "", new + tail, out[names[0]]
    for stage, name in zip(STAGES, names, strict=True):
        got = out.get(name)
        if stage != "ingest":
            if not m.usable:
                break
            if got is None:
                return None
            if stage == "viterbi":  # ...|world=<the stored world's hash, or ->|<viterbi's>
                pre, post = f"{key}|world=", f"|{settings.key(stage)}"
                if not (got.key.startswith(pre) and got.key.endswith(post)):
                    return None
                world = got.key[len(pre) : -len(post)]
                if world in ("", "missing") or (
                    world != "-" and index.world_file(world) not in listing
                ):
                    return None
                key = got.key
            else:
                key = f"{key}|{settings.key(stage)}"
                if got.key != key:
                    return None
        assert got is not None
        if got.usable and any(f"{t}/trace={trace}/{_PART}" not in listing for t in OUTPUTS[stage]):
            return None
        m = got
    path = index.world_file(world) if world not in ("", "-") else ""
    return index.Row(trace, raw_name, new, settings_keys(settings), path, b""), out


def rekey_store(
    store: Store,
    listing: Mapping[str, Stat],
    inputs: Mapping[str, tuple[str, dict[str, Stat]]],
    settings: Settings,
) -> dict[str, index.Row]:
    """:func:`rekeyed` of each of these traces (trace id -> (raw name, its objects)) that has
    an ingest manifest: their manifests are read (concurrently) and those rekeyed PUT again;
    trace id -> index row (stats empty) of each trace so brought up to date."""
    todo = {t: v for t, v in inputs.items() if index.manifest_names(t)[0] in listing}
    docs = read_many(store, [n for t in todo for n in index.manifest_names(t) if n in listing])
    rows: dict[str, index.Row] = {}
    puts: dict[str, bytes] = {}
    for t, (raw_name, objects) in todo.items():
        try:
            ms = {n: parse_manifest(docs[n], n) for n in index.manifest_names(t) if n in docs}
        except SchemaError:
            continue
        got = rekeyed(t, raw_name, objects, ms, settings, listing)
        if got is not None:
            rows[t] = got[0]
            puts.update({n: manifest_bytes(m) for n, m in got[1].items()})
    write_many(store, puts)
    return rows


def for_store(settings: Settings, store: Store) -> Settings:
    """shells.for_dataset on a store: the root's own rosbag.yaml object in the ingest key."""
    try:
        data = store.read_bytes(CONFIG_NAME)
    except FileNotFoundError:
        return replace(settings, bag_config="")
    return replace(settings, bag_config=hashlib.sha256(data).hexdigest()[:16])


def trace_objects(trace: str) -> list[str]:
    """The objects a trace's stages own: its partitions of every table, then its manifests."""
    parts = [f"{t}/trace={trace}/{_PART}" for t in PARTITIONED]
    return parts + index.manifest_names(trace)


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _fetch(store: Store, names: Iterable[str], root: Path) -> dict[str, str]:
    """GET each object that exists into ``root`` (same name), concurrently; name -> SHA-256
    of its bytes."""
    return {n: _digest((root / n).read_bytes()) for n in fetch_many(store, names, root)}


def _local_files(root: Path) -> dict[str, Path]:
    return {p.relative_to(root).as_posix(): p for p in sorted(root.rglob("*")) if p.is_file()}


def _write_back(store: Store, root: Path, trace: str, fetched: dict[str, str]) -> None:
    """PUT what the stages changed in the scratch root, in the order that keeps a killed run
    harmless: the dirty mark, partitions and worlds, deletions, manifests last."""
    own = set(trace_objects(trace))
    now = {
        n: p
        for n, p in _local_files(root).items()
        if not n.startswith((RAW, "compact/")) and n != CONFIG_NAME
    }
    changed = {n: p for n, p in now.items() if fetched.get(n) != _digest(p.read_bytes())}
    gone = sorted(n for n in fetched if n in own and n not in now)
    manifests = sorted(n for n in changed if n.startswith("manifests/"))
    data = sorted(n for n in changed if n not in manifests)
    if any(n in own for n in data) or gone:  # the compaction folds this trace in
        store.write_bytes(f"compact/dirty/{trace}", b"")
    write_many(store, {n: changed[n].read_bytes() for n in data})
    delete_many(store, gone)
    write_many(store, {n: changed[n].read_bytes() for n in manifests})


@cache
def _open(url: str) -> Store:
    """One Store (one client, its connections kept) per URL in a worker process."""
    return Store(url)


def task_listing(listing: Mapping[str, Stat], raw_name: str) -> dict[str, Stat]:
    """What of a root's listing remote_trace_task of ``raw_name`` is given: the input's
    objects, its trace's own objects, the stored worlds and the root's rosbag.yaml."""
    raw_name = raw_name.rstrip("/")
    inside = raw_name + "/"
    objects = {n: st for n, st in listing.items() if n == raw_name or n.startswith(inside)}
    trace = trace_of(raw_name, list(objects) != [raw_name])
    names = [*trace_objects(trace), CONFIG_NAME]
    out = {n: listing[n] for n in names if n in listing}
    worlds = {n: st for n, st in listing.items() if n.startswith("worlds/")}
    return dict(sorted({**objects, **out, **worlds}.items()))


def remote_trace_task(
    store_url: str | Store,
    raw_name: str,
    settings: Settings,
    force: bool = False,
    listing: Mapping[str, Stat] | None = None,
) -> Result:
    """Bring one trace of an object-store root up to date: ``raw_name`` is its input's name
    relative to the root (``raw/a.mcap``, or a rosbag2 folder ``raw/bag``); ``settings`` as
    the caller made them for that root (for_store); ``force``: run every stage; ``listing``:
    task_listing of the caller's listing of the root, taken under the root's lease (the
    objects not in it are not asked for; None: ask for each). Returns shells.Result: (trace,
    manifests of what ran, seconds, processed-index row or None); the row's ``stats`` are
    empty, filled by the caller after the tasks (bucket.fill_stats). Only the store's URL
    travels to a worker; it makes its own client."""
    store = store_url if isinstance(store_url, Store) else _open(store_url)
    raw_name = raw_name.rstrip("/")
    if listing is not None:
        inside = raw_name + "/"
        objects = {n: st for n, st in listing.items() if n == raw_name or n.startswith(inside)}
    elif raw_name.endswith((".mcap", ".db3")):
        st = store.stat(raw_name)
        objects = {raw_name: st} if st is not None else {}
    else:  # a folder (raw_inputs gives no other kind of file)
        objects = store.list(raw_name + "/")
    folder = list(objects) != [raw_name]
    trace = trace_of(raw_name, folder and bool(objects))
    gone = Manifest("process", trace, "skipped", f"{raw_name}: removed during the run")
    if not objects:  # removed since it was listed: nothing final, the next run looks again
        return trace, [gone], 0.0, None
    key = object_key(raw_name, objects)  # before the bytes: a change meanwhile reruns next time
    if listing is None:
        worlds = [n for n in store.list("worlds/") if posixpath.dirname(n) == "worlds"]
        wanted = [*trace_objects(trace), *worlds, CONFIG_NAME]
    else:
        wanted = [n for n in listing if n not in objects]
    scratch = Path(tempfile.mkdtemp(prefix=f"sitcost-{trace[:40]}-"))
    try:
        root = scratch / "root"
        dp = DataPaths(root)
        root.mkdir()
        try:
            for name in objects:  # the input: whole, the stages read it from a local file
                store.get(name, root / name)
        except FileNotFoundError:
            return trace, [gone], 0.0, None
        fetched = _fetch(store, wanted, root)
        result = run_trace(dp, root / raw_name, settings, force, key)
        _write_back(store, root, trace, fetched)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    row = result[3]
    if row is not None:
        row = row._replace(stats=b"")
    return result[0], result[1], result[2], row
