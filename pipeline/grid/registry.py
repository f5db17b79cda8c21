"""The planners by name: imports every planner module, so that all of them are registered.

Planner modules register their classes with ``pipeline.grid.planners.register_planner``; code
that makes planners by name (the protocol, the CLI, the report) goes through this module, and
no planner module imports it.
"""

from __future__ import annotations

from pipeline.grid import observant, planners
from pipeline.grid.planners import PLANNERS, GridPlanner

MODULES = (planners, observant)  # every module that registers planners


def planner_names() -> list[str]:
    """The registered planner names, in registration order."""
    return list(PLANNERS)


def make_planner(name: str) -> GridPlanner:
    """A fresh planner of the registered ``name``."""
    try:
        return PLANNERS[name]()
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; registered: {', '.join(PLANNERS)}") from None
