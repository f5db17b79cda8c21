"""Stage 1, ingest: a log (the project's MCAP trace or a Nav2 robot's ROS 2 bag) -> the steps,
beliefs, truth and traces partitions; a log that cannot be read goes to rejects with a reason."""

from pipeline.stages.ingest.common import STAGE, display_path, reject_row, trace_id
from pipeline.stages.ingest.dispatch import ingest_trace

__all__ = ["STAGE", "display_path", "ingest_trace", "reject_row", "trace_id"]
