"""What the two ingests share: trace ids, how inputs are named, rejects, and landing the
staging tables (steps, beliefs, truth, traces) with the manifest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import polars as pl

from pipeline.core import paths, tables
from pipeline.core.manifest import Manifest, write_manifest
from pipeline.core.paths import DataPaths

STAGE = "ingest"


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
    return " ".join(str(exc).split())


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
