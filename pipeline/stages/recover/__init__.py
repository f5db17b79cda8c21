"""Recovery of a bag's traversals on its own arc-position model, and recovery health."""

from pipeline.stages.recover.events import recover_bag
from pipeline.stages.recover.health import trace_health

__all__ = ["recover_bag", "trace_health"]
