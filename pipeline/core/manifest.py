"""Per-trace stage manifests: the last file a stage writes, and the Makefile's target.

A manifest records the stage's outcome for one trace (ok, partial, rejected or skipped), so that a
rejected trace is not retried by the next ``make`` and the stages after it know to skip it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import orjson

from pipeline.core.atomic import write_json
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

    @property
    def usable(self) -> bool:
        """The stage produced output that later stages can read."""
        return self.status in ("ok", "partial")


def write_manifest(dp: DataPaths, m: Manifest) -> Path:
    path = dp.manifest(m.stage, m.trace)
    write_json(path, asdict(m))
    return path


def read_manifest(dp: DataPaths, stage: str, trace: str) -> Manifest | None:
    path = dp.manifest(stage, trace)
    if not path.exists():
        return None
    try:
        return Manifest(**orjson.loads(path.read_bytes()))
    except (orjson.JSONDecodeError, TypeError) as exc:
        raise SchemaError(f"{path}: malformed manifest ({exc})") from exc
