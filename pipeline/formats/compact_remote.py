"""The compacted layer of an object-store data root: pipeline.formats.compact on a scratch copy
of what one compaction reads, its new files then PUT whole, the version pointer last.

The scratch root gets the version pointer, the leaf indexes it lists, the dirty marks, the
staging partitions of the dirty traces (of every trace for a rebuild) and, as the segment
writes need them, the old segments of the leaves they rewrite; ``compact.compact`` runs there
unchanged. Then the new segments and indexes go up, ``compact/current.json`` is replaced (the
commit: one PUT, so a reader sees the old version or the new), the marks taken are deleted and
the files neither version lists are removed. Killed before the commit, the bucket keeps the
previous version whole and the marks (the next compaction redoes the work). The layout on the
bucket is the local one, byte for byte. The caller holds the data root's lease.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.core.tables import PART
from pipeline.core.transfer import BATCH, delete_many, fetch_many, write_many
from pipeline.formats import compact
from pipeline.formats.versions import TABLES, current_file, read_version

__all__ = ["compact_store"]

_DIRTY = "compact/dirty/"
_CURRENT = "compact/current.json"


def _fetch(store: Store, name: str, root: Path) -> bool:
    try:
        store.get(name, root / name)
    except FileNotFoundError:
        return False
    return True


def _here(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
    return [fn(x) for x in items]


def _fetching(store: Store, dp: DataPaths, mapper: compact.Mapper) -> compact.Mapper:
    """``mapper``, the old segments its tasks read fetched first."""

    def run(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
        need = sorted({rel for task in items for rel in task.old})
        missing = [f"compact/{rel}" for rel in need if not (dp.compact / rel).exists()]
        fetch_many(store, missing, dp.root)
        return mapper(fn, items)

    return run


def compact_store(
    store: Store,
    *,
    leaf_traces: int | None = None,
    full: bool = False,
    mapper: Callable[[Callable[[Any], Any], list[Any]], list[Any]] | None = None,
) -> compact.Result:
    """compact.compact on the store (same arguments; ``mapper`` runs the segment writes on the
    scratch root: local processes, default one after another here)."""
    scratch = Path(tempfile.mkdtemp(prefix="sitcost-compact-"))
    try:
        root = scratch / "root"
        dp = DataPaths(root)
        listing = store.list("compact/")
        marks = [n for n in listing if n.startswith(_DIRTY) and "/" not in n[len(_DIRTY) :]]
        marks = [n for n in marks if not n[len(_DIRTY) :].startswith(".")]
        if not (marks or full or leaf_traces is not None) and _CURRENT in listing:
            return compact.Result(None, 0, 0, 0)  # nothing changed: no need to read the version
        cur = read_version(dp) if _fetch(store, _CURRENT, root) else None
        indexes = [f"compact/{lf.index}" for lf in cur.leaves.values()] if cur else []
        fetch_many(store, indexes, root)
        (dp.compact / "dirty").mkdir(parents=True, exist_ok=True)
        for n in marks:
            (root / n).touch()
        rebuild = full or cur is None or (leaf_traces not in (None, cur.leaf_traces))
        if rebuild:
            staged = [n for t in TABLES for n in store.list(f"{t}/") if n.endswith(f"/{PART}")]
            fetch_many(store, staged, root)
        else:
            fresh = [n[len(_DIRTY) :] for n in marks]
            fetch_many(store, [f"{t}/trace={x}/{PART}" for x in fresh for t in TABLES], root)
        res = compact.compact(
            dp,
            leaf_traces=leaf_traces,
            full=full,
            mapper=_fetching(store, dp, mapper or _here),
        )
        if res.version is None:
            return res
        new = read_version(dp)
        assert new is not None
        up = [rel for rel in sorted(new.listed()) if f"compact/{rel}" not in listing]
        for i in range(0, len(up), BATCH):
            batch = up[i : i + BATCH]
            write_many(store, {f"compact/{r}": (dp.compact / r).read_bytes() for r in batch})
        store.put(current_file(dp), _CURRENT)  # the commit
        delete_many(store, marks)
        keep = {f"compact/{rel}" for rel in (*new.listed(), *new.previous)}
        folders = tuple(f"compact/{sub}/" for sub in (*TABLES, "index"))
        delete_many(store, [n for n in listing if n.startswith(folders) and n not in keep])
        return res
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
