"""Recovery of a bag's traversals on its own arc-position model, and recovery health."""

from pipeline.stages.recover.events import recover_bag
from pipeline.stages.recover.health import trace_health
from pipeline.stages.recover.stage import bag_events, cells_health, recovery_method

__all__ = ["bag_events", "cells_health", "recover_bag", "recovery_method", "trace_health"]
