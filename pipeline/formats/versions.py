"""The compacted layer's committed version: ``compact/current.json`` and the files it lists.

What a reader needs to find the segments of each table (pipeline.formats.compact writes them);
JSON and paths only, so that opening the views costs no Parquet library.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import orjson

from pipeline.core.errors import SchemaError
from pipeline.core.paths import DataPaths

__all__ = [
    "FORMAT",
    "TABLES",
    "Leaf",
    "Version",
    "current_file",
    "parse_version",
    "pending",
    "read_version",
    "table_files",
]

TABLES = (
    "traces", "steps", "beliefs", "truth", "viterbi", "events", "health", "recoveries", "rejects",
)  # fmt: skip
FORMAT = 1


@dataclass(frozen=True)
class Leaf:
    """One leaf of a version: its trace count, index file and a segment per table with rows
    (paths relative to ``compact/``)."""

    traces: int
    index: str
    files: dict[str, str]


@dataclass(frozen=True)
class Version:
    number: int
    leaf_traces: int
    leaves: dict[str, Leaf]  # trie prefix -> leaf
    previous: tuple[str, ...] = ()  # files only the previous version lists (kept one round)

    def files(self, table: str) -> list[str]:
        """The table's segments (relative to ``compact/``) in trace order."""
        return [lf.files[table] for _, lf in sorted(self.leaves.items()) if table in lf.files]

    def listed(self) -> set[str]:
        return {f for lf in self.leaves.values() for f in (lf.index, *lf.files.values())}

    def to_json(self) -> bytes:
        doc = {
            "format": FORMAT,
            "version": self.number,
            "leaf_traces": self.leaf_traces,
            "leaves": {
                p: {"traces": lf.traces, "index": lf.index, "files": lf.files}
                for p, lf in sorted(self.leaves.items())
            },
            "previous": sorted(self.previous),
        }
        return orjson.dumps(doc, option=orjson.OPT_INDENT_2 | orjson.OPT_SORT_KEYS)


def current_file(dp: DataPaths) -> Path:
    return dp.compact / "current.json"


def read_version(dp: DataPaths) -> Version | None:
    """The committed version, or None before the first compaction."""
    path = current_file(dp)
    if not path.exists():
        return None
    return parse_version(path.read_bytes(), str(path))


def parse_version(data: bytes, path: str) -> Version:
    """The version pointer's bytes (from ``path``, named in the error) as a Version."""
    try:
        doc = orjson.loads(data)
        if doc["format"] != FORMAT:
            raise SchemaError(f"{path}: compacted-layer format {doc['format']}, expected {FORMAT}")
        return Version(
            number=int(doc["version"]),
            leaf_traces=int(doc["leaf_traces"]),
            leaves={
                p: Leaf(int(lf["traces"]), str(lf["index"]), dict(lf["files"]))
                for p, lf in doc["leaves"].items()
            },
            previous=tuple(doc.get("previous", ())),
        )
    except (orjson.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"{path}: malformed version pointer ({exc})") from exc


def table_files(dp: DataPaths, table: str, version: Version | None = None) -> list[Path]:
    """Absolute paths of a table's segments in the committed (or given) version."""
    v = read_version(dp) if version is None else version
    return [] if v is None else [dp.compact / f for f in v.files(table)]


def pending(dp: DataPaths) -> int:
    """How many traces changed in staging since the last commit (dirty marks)."""
    d = dp.compact / "dirty"
    return sum(1 for _ in os.scandir(d)) if d.is_dir() else 0
