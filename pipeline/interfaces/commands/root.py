"""The ``root`` command: ``root copy SRC DST`` copies a data root between a disk and a bucket
(folder -> bucket, bucket -> folder, bucket -> bucket, folder -> folder).

Every stored path is relative to the data root, so the copy is a data root as usable as its
source. Objects are copied whole, the ones that say work is finished last: every other object,
then the manifests, then the compacted layer's version pointer, then the cost lookup. A copy
killed part way leaves no manifest or pointer for what it did not copy. Locks and temporary
files are not copied.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path

from pipeline.core import paths
from pipeline.core.atomic import replacing
from pipeline.core.errors import UsageError
from pipeline.core.store import Store
from pipeline.interfaces.commands.base import Subparsers, command

__all__ = ["copy_root", "register"]

Location = Path | Store

# written last, in this order: what says "finished" lands after what it describes
_LAST = ("compact/current.json", "models/costs.parquet")


def _skipped(name: str) -> bool:
    """Locks, lease objects and temporary files: a run's, never the data's."""
    base = name.rsplit("/", 1)[-1]
    return (
        name == ".lock"
        or name.startswith(".lock.")
        or base == ".lock"
        or base.startswith(".taken-")
        or (base.startswith(".") and base.endswith(".tmp"))
    )


def _order(name: str) -> tuple[int, str]:
    if name in _LAST:
        return 2 + _LAST.index(name), name
    return (1 if name.startswith("manifests/") else 0), name


def _names(src: Location) -> list[str]:
    """The root-relative names of every file or object of a data root, in copy order."""
    if isinstance(src, Store):
        found = list(src.list())
    else:
        found = []
        for top, dirs, files in os.walk(src):
            dirs.sort()
            rel = Path(top).relative_to(src).as_posix()
            found += [f if rel == "." else f"{rel}/{f}" for f in files]
    return sorted((n for n in found if not _skipped(n)), key=_order)


def _empty(dst: Location) -> bool:
    if isinstance(dst, Store):
        return not dst.list()
    return not dst.exists() or (dst.is_dir() and not any(dst.iterdir()))


def _copy_one(src: Location, dst: Location, name: str) -> None:
    if isinstance(dst, Store):
        if isinstance(src, Store):
            dst.fs.copy(src.key(name), dst.key(name))
        else:
            dst.put(src / name, name)
        return
    target = dst / name
    target.parent.mkdir(parents=True, exist_ok=True)
    with replacing(target) as tmp:
        if isinstance(src, Store):
            src.get(name, tmp)
        else:
            import shutil

            shutil.copy2(src / name, tmp)  # keeps the mtime that a local index compares


def copy_root(src: Location, dst: Location) -> Iterator[str]:
    """Copy data root ``src`` into the empty (or absent) ``dst``; yields each name copied.

    UsageError when ``src`` has nothing or ``dst`` is not empty (a copy never merges two roots).
    """
    if src == dst:
        raise UsageError(f"{src}: source and destination are the same data root")
    names = _names(src)
    if not names:
        raise UsageError(f"{src}: no data root there (nothing to copy)")
    if not _empty(dst):
        raise UsageError(f"{dst}: not empty; copy a data root into an empty place")
    for name in names:
        _copy_one(src, dst, name)
        yield name


def _lock(src: Location) -> AbstractContextManager[None]:
    """A reader's lock on the source (its lease on a bucket): no run rewrites it while it is
    copied."""
    if isinstance(src, Store):
        from pipeline.core.lease import store_lock

        return store_lock(src, "sitcost root copy", shared=True)
    from pipeline.core.lock import data_lock

    return data_lock(src, "sitcost root copy", shared=True)


def _copy_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("src", help="data root to copy: a folder, file:// or s3://bucket/prefix URL")
    p.add_argument("dst", help="where to: an empty or absent folder, or an empty bucket prefix")


def _run_copy(args: argparse.Namespace) -> int:
    src, dst = paths.data_location(args.src), paths.data_location(args.dst)
    if isinstance(src, Path) and not src.is_dir():
        raise UsageError(f"{src}: no such data root")
    n = 0
    with _lock(src):
        for n, _ in enumerate(copy_root(src, dst), 1):
            if n % 500 == 0:
                print(f"root copy: {n} files", file=sys.stderr, flush=True)
    print(f"copied {n} files from {src} to {dst}")
    return 0


def _root_options(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="root_command", required=True, metavar="{copy}")
    c = sub.add_parser(
        "copy",
        help="copy a data root between a folder and a bucket",
        description="Copy every table, manifest, model and raw trace of data root SRC into "
        "DST (empty or absent), manifests and the lookup last. Either may be a folder, a "
        "file:// URL or s3://bucket/prefix (endpoint and credentials from the AWS_* "
        "environment variables). --data is not read.",
    )
    _copy_options(c)
    c.set_defaults(fn=_run_copy)


def register(sub: Subparsers) -> None:
    """Add ``root`` (``root copy``)."""
    command(
        sub,
        "root",
        "copy a data root between a folder and a bucket",
        _root_options,
        None,
    ).set_defaults(takes_store=True)
