"""Atomic writes, the one way every stage writes a file: a temporary name beside the target,
renamed onto it when complete, so a crash leaves the old file or none, never half of one.
JSON files are written by :func:`write_json`, in one format (:func:`json_bytes`).

Temporary names carry the host and the process, so writers on several hosts never collide.
"""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import orjson


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path to write; it replaces ``path`` when the block ends without error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{socket.gethostname()}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Write bytes to path atomically."""
    with replacing(path) as tmp:
        tmp.write_bytes(data)


def json_bytes(doc: object, *, sort_keys: bool = True) -> bytes:
    """The project's JSON text: two-space indent, keys sorted (the same document gives the same
    bytes; non-string keys written as strings), a newline at the end. ``sort_keys=False`` keeps
    the document's own key order (the grid's reports are written in reading order)."""
    option = orjson.OPT_INDENT_2 | orjson.OPT_NON_STR_KEYS
    return orjson.dumps(doc, option=option | orjson.OPT_SORT_KEYS if sort_keys else option) + b"\n"


def write_json(path: Path, doc: object, *, sort_keys: bool = True) -> None:
    """Write ``doc`` to path atomically as :func:`json_bytes`."""
    write_atomic(path, json_bytes(doc, sort_keys=sort_keys))


@contextmanager
def replacing_dir(path: Path) -> Iterator[Path]:
    """A temporary folder path of the same name to fill; it becomes ``path`` (which must not
    exist) when the block ends without error. Writers that name files after their folder
    (rosbag2) see the final name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    holder = path.with_name(f".{path.name}.{socket.gethostname()}.{os.getpid()}.tmp")
    shutil.rmtree(holder, ignore_errors=True)
    holder.mkdir()
    try:
        yield holder / path.name
        os.replace(holder / path.name, path)
    finally:
        shutil.rmtree(holder, ignore_errors=True)
