"""An independent ROS 2 bag writer, its graphs and truth, and the scorer of a recovery against
that truth; shares no code with the project's simulator or pipeline."""

__all__ = ["amcl", "bagio", "graphs", "messages", "robot", "schedule", "write"]
