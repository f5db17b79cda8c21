"""Formats on disk: MCAP traces, ROS 2 bags, the catalog of ingested traces, the compacted
layer and DuckDB views over the tables."""

__all__ = ["catalog", "compact", "db", "foxglove", "rosbag", "trace"]
