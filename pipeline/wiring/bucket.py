"""The local executor on an object-store data root: ``sitcost process --data s3://...``.

As pipeline.wiring.run does on a disk, under the root's lease (pipeline.core.lease): one
listing of the root gives the raw inputs (raw/), the traces whose input is gone (their objects
removed) and each trace's (size, ETag) stats for the processed index (the object
``manifests/processed.parquet``); the stale traces go to local worker processes, each running
pipeline.wiring.remote.remote_trace_task; the index is replaced; what changed is folded into
the compacted layer on the bucket (pipeline.formats.compact_remote).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator

from pipeline.core.errors import UsageError
from pipeline.core.lease import store_lock
from pipeline.core.manifest import Manifest
from pipeline.core.store import Stat, Store
from pipeline.core.tables import PART
from pipeline.core.transfer import delete_many, stat_many, write_many
from pipeline.core.workers import parallel_map
from pipeline.formats import compact
from pipeline.formats.compact_remote import compact_store
from pipeline.formats.db import PARTITIONED
from pipeline.wiring import index
from pipeline.wiring.remote import (
    for_store,
    object_key,
    raw_inputs,
    rekey_store,
    remote_trace_task,
    task_listing,
    trace_of,
)
from pipeline.wiring.run import local_mapper, say_compacted, say_removed, say_up_to_date
from pipeline.wiring.shells import STAGES, Result, Settings, report_progress, settings_keys

__all__ = [
    "Tasks",
    "Work",
    "check_store",
    "compact_bucket",
    "fill_stats",
    "inputs_of",
    "process_store",
    "prune_store",
    "read_index",
    "write_index",
]

# remote_trace_task's arguments: url, raw name, settings, force, listing
Work = tuple[str, str, Settings, bool, dict[str, Stat]]
Tasks = Callable[[list[Work]], Iterable[Result]]


# a listing page holds _PAGE objects; past _HEADS HEAD requests a page, list the root instead
_PAGE = 1000
_HEADS = 20


def inputs_of(listing: dict[str, Stat]) -> dict[str, tuple[str, dict[str, Stat]]]:
    """trace id -> (raw input name, its objects) of a root listing; UsageError when two
    inputs give one trace id."""
    out: dict[str, tuple[str, dict[str, Stat]]] = {}
    for name, objects in raw_inputs(listing).items():
        t = trace_of(name, list(objects) != [name])
        if t in out:
            raise UsageError(
                f"{out[t][0]} and {name} both give trace id {t!r}: rename one "
                "(their outputs would overwrite each other's)"
            )
        out[t] = (name, objects)
    return out


def _traces_in(listing: dict[str, Stat]) -> set[str]:
    """Every trace with a manifest or a partition in the listing."""
    out: set[str] = set()
    for name in listing:
        head, _, rest = name.partition("/")
        if head == "manifests" and rest.count("/") == 1 and rest.endswith(".json"):
            if rest.partition("/")[0] in STAGES:
                out.add(rest.partition("/")[2].removesuffix(".json"))
        elif head in PARTITIONED and rest.startswith("trace="):
            out.add(rest.partition("/")[0].removeprefix("trace="))
    return out


def prune_store(store: Store, listing: dict[str, Stat], present: Iterable[str]) -> list[str]:
    """Remove the partitions and manifests of every trace whose raw input is gone (its id is
    not in ``present``), its dirty mark put first; returns their ids."""
    gone = sorted(_traces_in(listing) - set(present))
    write_many(store, {f"compact/dirty/{t}": b"" for t in gone})
    parts = [f"{table}/trace={t}/{PART}" for t in gone for table in PARTITIONED]
    delete_many(store, [n for n in parts if n in listing])
    delete_many(store, [n for t in gone for n in index.manifest_names(t)])
    return gone


def read_index(store: Store) -> dict[str, index.Row]:
    """The processed index object (index.read on a store)."""
    try:
        data = store.read_bytes(index.INDEX_NAME)
    except FileNotFoundError:
        return {}
    return index.parse(data, store.url_of(index.INDEX_NAME))


def write_index(store: Store, rows: Iterable[index.Row]) -> None:
    """Replace the processed index object with these rows (one PUT)."""
    store.write_bytes(index.INDEX_NAME, index.encode(rows))


def check_store(
    store: Store,
    listing: dict[str, Stat],
    inputs: dict[str, tuple[str, dict[str, Stat]]],
    settings: Settings,
    gone: Iterable[str] = (),
) -> tuple[dict[str, index.Row], list[tuple[str, bool]]]:
    """(the processed index less the rows of the stale and gone traces, the stale inputs as
    (raw name, force)): run.check_index on a store, from its listing."""
    rows = read_index(store)
    for t in gone:
        rows.pop(t, None)
    keys = settings_keys(settings)
    check = index.StoreChecker(listing)
    stale: list[tuple[str, bool]] = []
    for t, (name, objects) in inputs.items():
        got = check.verdict(rows.get(t), name, object_key(name, objects), keys)
        if got != index.FRESH:
            rows.pop(t, None)
            stale.append((name, got == index.REDO))
    return rows, stale


def fill_stats(
    store: Store, rows: dict[str, index.Row], traces: Iterable[str], objects: int = 0
) -> None:
    """Give the rows of ``traces`` (as remote_trace_task returned them, no stats) the stats of
    their objects now: a HEAD per object (concurrent), or one listing of the root when that
    takes fewer requests (``objects``: about how many the root holds)."""
    todo = [t for t in traces if t in rows]
    if not todo:
        return
    names = [n for t in todo for n in index.object_names(t, rows[t].world)]
    if len(names) <= _HEADS * (1 + objects // _PAGE):
        listing = stat_many(store, names)
    else:
        listing = store.list()
    check = index.StoreChecker(listing)
    for t in todo:
        rows[t] = rows[t]._replace(stats=check.stats(t, rows[t].world))


def _task(args: Work) -> Result:
    return remote_trace_task(*args)


def process_store(
    store: Store,
    settings: Settings,
    jobs: int = 1,
    progress: bool = True,
    run_tasks: Tasks | None = None,
    mapper: compact.Mapper | None = None,
) -> list[Manifest]:
    """run.process_traces on an object-store root: every input under raw/, ``jobs`` local
    worker processes, then the compaction on the bucket. ``run_tasks(work)``: the results of
    remote_trace_task(*w) for each w, in any order (default: ``jobs`` local processes; a
    cluster's workers); ``mapper``: the segment writes' (run.local_mapper(jobs))."""
    out: list[Manifest] = []
    with store_lock(store, "sitcost process"):
        settings = for_store(settings, store)
        listing = store.list()  # once the lease is held: a waiting run sees the changes
        inputs = inputs_of(listing)
        gone = prune_store(store, listing, inputs)
        if progress:
            say_removed(gone, "raw object")
        rows, stale = check_store(store, listing, inputs, settings, gone)
        # copied from another storage: manifests keyed on its raw key, the same content
        named = {name: t for t, (name, _) in inputs.items()}
        moved = rekey_store(
            store, listing, {named[n]: inputs[named[n]] for n, _ in stale}, settings
        )
        stale = [(n, force) for n, force in stale if named[n] not in moved]
        if progress and moved:
            print(
                f"{len(moved)} traces copied from another storage, their content unchanged: "
                "manifests rekeyed, no stage run",
                file=sys.stderr,
                flush=True,
            )
        if progress:
            say_up_to_date(len(inputs), len(stale))
        t0 = time.perf_counter()
        work = [
            (store.url, name, settings, force, task_listing(listing, name)) for name, force in stale
        ]
        results: list[Result] = []

        def kept(it: Iterable[Result]) -> Iterator[Result]:
            for r in it:
                results.append(r)
                yield r

        got = run_tasks(work) if run_tasks is not None else parallel_map(_task, work, jobs)
        out.extend(report_progress(kept(got), len(stale), t0, progress))
        fresh = {r[0]: r[3] for r in results if r[3] is not None} | moved
        rows.update(fresh)
        fill_stats(store, rows, fresh, len(listing))
        if stale or moved or gone or index.INDEX_NAME not in listing:
            write_index(store, rows.values())
        compact_bucket(store, jobs, progress, mapper=mapper)
    return out


def compact_bucket(
    store: Store,
    jobs: int = 1,
    progress: bool = True,
    full: bool = False,
    mapper: compact.Mapper | None = None,
) -> compact.Result:
    """compact_remote.compact_store with the segment writes on ``jobs`` local processes (or
    ``mapper``); one line on stderr when it committed a version (as run.compact_tables)."""
    res = compact_store(store, full=full, mapper=mapper or local_mapper(jobs))
    if progress:
        say_compacted(res)
    return res
