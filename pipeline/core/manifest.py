"""Per-trace stage manifests: the last file a stage writes, and the Makefile's target.

A manifest records the stage's outcome for one trace (ok, partial, rejected or skipped), so that a
rejected trace is not retried by the next ``make`` and the stages after it know to skip it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import orjson

from pipeline.core.atomic import json_bytes, write_atomic
from pipeline.core.errors import SchemaError
from pipeline.core.paths import DataPaths

STATUSES = ("ok", "partial", "rejected", "skipped")


@dataclass(frozen=True)
class Manifest:
    stage: str
    trace: str
    status: str
    reason: str = ""
    rows: dict[str, int] = field(default_factory=dict)
    key: str = ""  # fingerprint of the inputs and settings; a different key means stale
    # ingest's: the raw input's MD5 (hex; a rosbag2 folder's: ``<name>:<md5>`` of each file
    # in it, joined by commas), which a copy to another storage keeps while the key's raw part
    # (size and mtime, or ETag) changes
    digest: str = ""

    @property
    def usable(self) -> bool:
        """The stage produced output that later stages can read."""
        return self.status in ("ok", "partial")


def manifest_bytes(m: Manifest) -> bytes:
    """A manifest file's bytes."""
    return json_bytes(asdict(m))


def parse_manifest(data: bytes, where: str) -> Manifest:
    """A manifest from its file's bytes; SchemaError naming ``where`` when malformed."""
    try:
        return Manifest(**orjson.loads(data))
    except (orjson.JSONDecodeError, TypeError) as exc:
        raise SchemaError(f"{where}: malformed manifest ({exc})") from exc


def write_manifest(dp: DataPaths, m: Manifest) -> Path:
    path = dp.manifest(m.stage, m.trace)
    write_atomic(path, manifest_bytes(m))
    return path


def read_manifest(dp: DataPaths, stage: str, trace: str) -> Manifest | None:
    path = dp.manifest(stage, trace)
    if not path.exists():
        return None
    return parse_manifest(path.read_bytes(), str(path))
