"""Data roots for tests: copies of the session's small simulated traces, processed or not."""

from __future__ import annotations

import shutil
from pathlib import Path

from pipeline.core.paths import DataPaths
from pipeline.wiring.run import Settings, process_traces


def copy_raw(small_raw: Path, root: Path, n: int | None = None) -> DataPaths:
    """A data root at ``root`` whose raw/ holds the first ``n`` small traces (all: None)."""
    dp = DataPaths(root)
    dp.raw.mkdir(parents=True)
    for f in sorted(small_raw.glob("*.mcap"))[:n]:
        shutil.copy2(f, dp.raw / f.name)
    return dp


def processed(small_raw: Path, root: Path, n: int | None = None) -> DataPaths:
    """:func:`copy_raw`, then every trace through ingest, Viterbi and traversals."""
    dp = copy_raw(small_raw, root, n)
    process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    return dp
