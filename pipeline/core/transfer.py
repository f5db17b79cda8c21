"""Many objects of a Store at once: the GETs, PUTs or deletes of one batch run concurrently
(fsspec's async batches), where one after another would wait a round trip each."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from fsspec.asyn import sync

from pipeline.core.store import Stat, Store

__all__ = ["BATCH", "delete_many", "fetch_many", "read_many", "stat_many", "write_many"]

BATCH = 1000  # objects in memory at once


def read_many(store: Store, names: Iterable[str]) -> dict[str, bytes]:
    """The bytes of each named object that exists (name -> bytes; the missing are left out).
    Names are literal (no glob characters: ids, hashes, the layout's own names)."""
    names = list(dict.fromkeys(names))
    if not names:
        return {}
    keys = {store.key(n): n for n in names}
    got = store.fs.cat(list(keys), on_error="return")
    out: dict[str, bytes] = {}
    for key, value in got.items():
        if isinstance(value, FileNotFoundError):
            continue
        if isinstance(value, BaseException):
            raise value
        out[keys[key]] = value
    return dict(sorted(out.items()))


def fetch_many(store: Store, names: Iterable[str], root: Path) -> list[str]:
    """Write each named object that exists to ``root / name`` (its folder made), BATCH at a
    time; returns the names fetched, sorted."""
    names = list(dict.fromkeys(names))
    out: list[str] = []
    for i in range(0, len(names), BATCH):
        for name, data in read_many(store, names[i : i + BATCH]).items():
            dest = root / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
            out.append(name)
    return sorted(out)


def stat_many(store: Store, names: Iterable[str]) -> dict[str, Stat]:
    """Store.stat of each named object that exists (HEAD requests, concurrently)."""
    keys = {store.key(n): n for n in dict.fromkeys(names)}
    if not keys:
        return {}
    fs = store.fs

    async def infos(batch: list[str]) -> list[Any]:
        return await asyncio.gather(*(fs._info(k) for k in batch), return_exceptions=True)

    todo = list(keys)
    got: list[Any] = []
    for i in range(0, len(todo), BATCH):
        got += sync(fs.loop, infos, todo[i : i + BATCH])
    out: dict[str, Stat] = {}
    for name, info in zip(keys.values(), got, strict=True):
        if isinstance(info, FileNotFoundError):
            continue
        if isinstance(info, BaseException):
            raise info
        if info.get("type") == "file":
            out[name] = Stat(int(info["size"]), str(info.get("ETag", "")).strip('"'))
    return dict(sorted(out.items()))


def write_many(store: Store, objects: Mapping[str, bytes]) -> None:
    """PUT each object whole (name -> bytes), concurrently: none is ordered before another."""
    if objects:
        store.fs.pipe({store.key(n): data for n, data in objects.items()})


def delete_many(store: Store, names: Iterable[str]) -> None:
    """Remove the named objects (those not there are no fault)."""
    keys = [store.key(n) for n in names]
    if keys:
        with contextlib.suppress(FileNotFoundError):
            store.fs.rm(keys)
