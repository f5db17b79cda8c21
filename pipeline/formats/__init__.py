"""Formats on disk: MCAP traces, ROS 2 bags, the catalog of ingested traces, the compacted
layer and DuckDB views over the tables."""

__all__ = ["catalog", "compact", "compact_remote", "db", "foxglove", "rosbag", "trace", "versions"]
