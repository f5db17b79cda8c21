"""What the two ingests share: trace ids, how inputs are named, rejects, and landing the
staging tables (steps, beliefs, truth, traces) with the manifest."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from pipeline.core import paths, tables
from pipeline.core.errors import TraceError
from pipeline.core.manifest import Manifest, write_manifest
from pipeline.core.paths import DataPaths

STAGE = "ingest"
# A world hash names a file in worlds/: only hex digits, whatever a log claims. A world name
# names datasets/worlds/<name>.yaml: no dots, no separators, whatever a log claims.
WORLD_HASH = re.compile(r"[0-9a-f]{8,64}")
WORLD_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,79}")
MAX_REASON = 400  # characters of a reject reason: one line, however long what it quotes


def trace_id(path: Path) -> str:
    """A trace's id: its file name without the extension (a rosbag2 folder: its name), made safe
    as a partition value and a file name (pipeline.core.paths.safe_trace_id); the traces table
    keeps the file's own name."""
    p = Path(path)
    return paths.safe_trace_id(p.name if p.is_dir() else p.stem)


def display_path(path: Path, dp: DataPaths) -> str:
    """How tables and messages name an input: relative to the data root when inside it (the same
    data in two places gives the same tables), else absolute (the same input however it was
    named: a relative path on one machine, an absolute one on a cluster's workers)."""
    full = Path(path).resolve()
    try:
        return str(full.relative_to(dp.root.resolve()))
    except ValueError:
        return str(full)


def reject_row(path: Path | str, stage: str, reason: str, partial: bool) -> pl.DataFrame:
    return pl.DataFrame(
        {"file": [str(path)], "stage": [stage], "reason": [reason], "partial": [partial]}
    )


def one_line(exc: BaseException) -> str:
    """The exception's message on one line of at most MAX_REASON characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= MAX_REASON else text[: MAX_REASON - 3] + "..."


def internal_fault(shown: str, reader: str, exc: Exception) -> TraceError:
    """What a reader's own failure on an input says (never its traceback nor its message): the
    input is set aside, the run goes on. The bounds and checks before it are meant to leave no
    such case; one that is left is a fault to report."""
    if isinstance(exc, MemoryError):
        return TraceError(shown, "needs more memory than this process may use: set aside")
    where = exc.__traceback__
    while where is not None and where.tb_next is not None:
        where = where.tb_next
    at = (
        ""
        if where is None
        else f" at {Path(where.tb_frame.f_code.co_filename).name}:{where.tb_lineno}"
    )
    return TraceError(
        shown,
        f"the {reader} failed on this input ({type(exc).__name__}{at}): set aside; "
        "please report it with the file",
    )


def clear(dp: DataPaths, trace: str) -> None:
    """Remove a trace's staging partitions and rejects (before it is ingested again)."""
    for folder in (dp.steps, dp.beliefs, dp.truth, dp.traces, dp.rejects):
        tables.remove_partition(folder, trace)


def write_and_return(dp: DataPaths, m: Manifest) -> Manifest:
    write_manifest(dp, m)
    return m


def reject(dp: DataPaths, trace: str, shown: str, exc: BaseException) -> Manifest:
    """Record an input that cannot be ingested: its rejects row and a rejected manifest."""
    reason = one_line(exc)
    tables.write_partition("rejects", dp.rejects, trace, reject_row(shown, STAGE, reason, False))
    return write_and_return(dp, Manifest(STAGE, trace, "rejected", reason))


@dataclass(frozen=True)
class Landing:
    """The staging tables of one ingested input, and what a salvaged one lost."""

    steps: pl.DataFrame
    beliefs: pl.DataFrame
    truth: pl.DataFrame | None
    traces: pl.DataFrame  # its one row
    lost: str | None  # a salvaged input: the rejects row's reason (what was lost, and why)
    note: str  # the manifest's note


def land(dp: DataPaths, trace: str, shown: str, out: Landing) -> Manifest:
    """Write an ingested input's partitions (and, when salvaged, its partial rejects row)."""
    tables.write_partition("steps", dp.steps, trace, out.steps)
    tables.write_partition("beliefs", dp.beliefs, trace, out.beliefs)
    if out.truth is not None:
        tables.write_partition("truth", dp.truth, trace, out.truth)
    tables.write_partition("traces", dp.traces, trace, out.traces)
    status = "ok"
    if out.lost:
        status = "partial"
        tables.write_partition(
            "rejects", dp.rejects, trace, reject_row(shown, STAGE, out.lost, True)
        )
    rows = {"steps": out.steps.height, "beliefs": out.beliefs.height}
    return write_and_return(dp, Manifest(STAGE, trace, status, out.note, rows))
