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
import shutil
import sys
from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path

from pipeline.core import paths
from pipeline.core.atomic import replacing, write_atomic
from pipeline.core.errors import UsageError
from pipeline.core.store import Store
from pipeline.interfaces.commands.base import Subparsers, command

__all__ = ["copy_root", "register"]

Location = Path | Store

# written last, in this order: what says "finished" lands after what it describes
_LAST = ("compact/current.json", "models/costs.parquet")
BATCH = 500  # objects copied concurrently
BATCH_BYTES = 64 << 20  # bytes held in memory at once
# an object up to this size is uploaded in one PUT (held in memory), so its ETag is its MD5
# and a processed trace's manifests still match it on the bucket (remote.rekeyed)
ONE_PUT = 1 << 30
COPY_OBJECT = 5 << 30  # the largest object one server-side CopyObject makes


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


def _phase(name: str) -> int:
    """Which of the copy's phases a name is in: 0 every other object, 1 the manifests, 2 the
    version pointer, 3 the lookup."""
    if name in _LAST:
        return 2 + _LAST.index(name)
    return 1 if name.startswith("manifests/") else 0


def _names(src: Location) -> dict[str, int]:
    """Every file or object of a data root (root-relative name -> size), sorted."""
    if isinstance(src, Store):
        found = {n: st.size for n, st in src.list().items()}
    else:
        found = {}
        for top, dirs, files in os.walk(src):
            dirs.sort()
            rel = Path(top).relative_to(src).as_posix()
            for f in files:
                found[f if rel == "." else f"{rel}/{f}"] = (Path(top) / f).stat().st_size
    return {n: size for n, size in sorted(found.items()) if not _skipped(n)}


def _empty(dst: Location) -> bool:
    if isinstance(dst, Store):
        return not dst.list()
    return not dst.exists() or (dst.is_dir() and not any(dst.iterdir()))


def _batches(names: list[str], sizes: dict[str, int]) -> Iterator[list[str]]:
    """Names in groups of at most BATCH objects and BATCH_BYTES bytes (a larger object alone)."""
    batch: list[str] = []
    held = 0
    for name in names:
        if batch and (len(batch) == BATCH or held + sizes[name] > BATCH_BYTES):
            yield batch
            batch, held = [], 0
        batch.append(name)
        held += sizes[name]
    if batch:
        yield batch


def _copy_batch(src: Location, dst: Location, names: list[str]) -> None:
    """Copy some objects, concurrently where a bucket is at either end."""
    from pipeline.core import transfer

    if isinstance(src, Store) and isinstance(dst, Store):
        _server_copy(src, dst, names)
    elif isinstance(dst, Store):
        assert isinstance(src, Path)
        if len(names) == 1:  # (a large object: one PUT up to ONE_PUT, multipart past it)
            dst.fs.put_file(str(src / names[0]), dst.key(names[0]), chunksize=ONE_PUT // 2)
        else:
            transfer.write_many(dst, {n: (src / n).read_bytes() for n in names})
    elif isinstance(src, Store):
        if len(names) == 1:  # (a large object: streamed, not held)
            (dst / names[0]).parent.mkdir(parents=True, exist_ok=True)
            with replacing(dst / names[0]) as tmp:
                src.get(names[0], tmp)
            return
        for name, data in transfer.read_many(src, names).items():
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            write_atomic(dst / name, data)
    else:
        for name in names:
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            with replacing(dst / name) as tmp:
                shutil.copy2(src / name, tmp)  # keeps the mtime that a local index compares


def _server_copy(src: Store, dst: Store, names: list[str]) -> None:
    """Server-side copies that keep each object's ETag (the raw key on a bucket): a multipart
    object part by part as it was made, a single-part one in one CopyObject (s3fs would split
    one over 150 MiB into parts)."""
    st = src.stat(names[0]) if len(names) == 1 else None
    if st is not None and "-" not in st.tag and st.size <= COPY_OBJECT:
        bucket, key, _ = dst.fs.split_path(dst.key(names[0]))
        from_bucket, from_key, _ = src.fs.split_path(src.key(names[0]))
        dst.fs.call_s3(
            "copy_object",
            Bucket=bucket,
            Key=key,
            CopySource={"Bucket": from_bucket, "Key": from_key},
        )
        dst.fs.invalidate_cache(dst.key(names[0]))
        return
    keys = [src.key(n) for n in names]
    dst.fs.copy(keys, [dst.key(n) for n in names], preserve_etag=True)


def copy_root(src: Location, dst: Location) -> Iterator[str]:
    """Copy data root ``src`` into the empty (or absent) ``dst``, phase by phase (every other
    object, the manifests, the version pointer, the lookup); yields each name copied.

    UsageError when ``src`` has nothing or ``dst`` is not empty (a copy never merges two roots).
    """
    if src == dst:
        raise UsageError(f"{src}: source and destination are the same data root")
    sizes = _names(src)
    if not sizes:
        raise UsageError(f"{src}: no data root there (nothing to copy)")
    if not _empty(dst):
        raise UsageError(f"{dst}: not empty; copy a data root into an empty place")
    for phase in range(2 + len(_LAST)):
        names = [n for n in sizes if _phase(n) == phase]
        for batch in _batches(names, sizes):
            _copy_batch(src, dst, batch)
            yield from batch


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
