"""The one place that knows both kinds of logs: a ROS 2 bag goes to the bag ingest, anything
else to the MCAP trace ingest."""

from __future__ import annotations

from pathlib import Path

from pipeline.core.manifest import Manifest
from pipeline.core.paths import DataPaths
from pipeline.formats.rosbag import is_bag
from pipeline.formats.trace import MAX_INFLATE
from pipeline.stages.ingest.bag import ingest_bag
from pipeline.stages.ingest.mcap_trace import ingest_mcap


def ingest_trace(path: Path, dp: DataPaths, max_inflate: int = MAX_INFLATE) -> Manifest:
    """Ingest one log (an MCAP trace, a rosbag2 folder or a bare ROS 2 MCAP) into the dataset
    at dp; never raises for bad input. ``max_inflate``: bytes one compressed chunk of a trace
    may inflate to (a larger claim is rejected)."""
    p = Path(path)
    if p.is_dir() or p.suffix == ".db3" or is_bag(p):  # any folder: a bag, or why it is not
        return ingest_bag(p, dp)
    return ingest_mcap(path, dp, max_inflate)
