"""The planner interface of the grid testbed and its reference planners, A* and SA* (two rules).

A planner is made by name from the registry (``pipeline.grid.registry.make_planner``, which
imports every planner module), told the map's shape and the
goal once per episode (``reset``), then given the observation of every step (``act``) and
returns an action code (``pipeline.grid.env``: WAIT, UP, DOWN, LEFT, RIGHT). It keeps its own
memory; ``expansions`` reports the search effort of its last decision (0 for planners that do
not search).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from pipeline.grid.astar import (
    EXPANSION_CAP,
    SCALE,
    SearchBuffers,
    astar,
    remember_blocked,
    remember_stochastic,
    remember_stochastic_study,
    search_buffers,
    unit_costs,
)
from pipeline.grid.env import Cell, Observation

PLANNERS: dict[str, Callable[[], GridPlanner]] = {}


class GridPlanner(ABC):
    """An agent's decision rule: one action per observation, with its own memory."""

    name: str = ""
    expansions: int = 0

    def situate(self, map_name: str, k: int) -> None:  # noqa: B027  (a hook, empty by default)
        """The episode's situation features (map name, K), told before ``reset``; planners
        that learned situation-dependent costs use them, the others ignore them."""

    @abstractmethod
    def reset(self, shape: tuple[int, int], goal: Cell) -> None:
        """Forget everything; a new episode on a map of ``shape`` (H, W) towards ``goal``."""

    @abstractmethod
    def act(self, obs: Observation) -> int:
        """The action for observation ``obs``."""


def register_planner(name: str) -> Callable[[type[GridPlanner]], type[GridPlanner]]:
    """Class decorator: make the planner available as ``name`` (its no-argument constructor)."""

    def add(cls: type[GridPlanner]) -> type[GridPlanner]:
        if name in PLANNERS:
            raise ValueError(f"planner {name!r} is registered twice")
        cls.name = name
        PLANNERS[name] = cls
        return cls

    return add


class MemoryAStar(GridPlanner):
    """Replans from scratch every step with capped A* on a memory map (unseen cells free)."""

    cap: int = EXPANSION_CAP

    def __init__(self) -> None:
        self.memory = np.zeros((1, 1), np.uint8)
        self.cost = np.zeros((1, 1), np.int32)
        self.path = np.zeros(1, np.int32)
        self.buffers: SearchBuffers = search_buffers(1, 1, self.cap)
        self.goal_index = 0
        self.expansions = 0

    def reset(self, shape: tuple[int, int], goal: Cell) -> None:
        if self.memory.shape != shape:
            self.buffers = search_buffers(shape[0], shape[1], self.cap)
            self.cost = np.zeros(shape, np.int32)
            self.path = np.zeros(shape[0] * shape[1], np.int32)
        self.memory = np.zeros(shape, np.uint8)
        self.cost[:] = SCALE  # the costs of the memory, kept up to date where it changes
        self.last: Cell | None = None
        self.goal_index = goal[0] * shape[1] + goal[1]
        self.expansions = 0

    @abstractmethod
    def remember(self, obs: Observation) -> None:
        """Fold the window of ``obs`` into ``self.memory``; it changes cells of the window and of
        the previous window, and the line just outside them."""

    def act(self, obs: Observation) -> int:
        self.remember(obs)
        r, c = obs.pos
        pr, pc = self.last if self.last is not None else obs.pos
        rad = obs.window.shape[0] // 2 + 1
        unit_costs(self.memory, self.cost, min(r, pr) - rad, max(r, pr) + rad + 1,
                   min(c, pc) - rad, max(c, pc) + rad + 1)  # fmt: skip
        self.last = obs.pos
        b = self.buffers
        action, expansions, _, _, _ = astar(
            self.cost, r * self.memory.shape[1] + c, self.goal_index, self.cap,
            b.g, b.parent, b.seen, b.closed, b.heap_key, b.heap_node, b.stamp, self.path,
        )  # fmt: skip
        self.expansions = int(expansions)
        return int(action)


@register_planner("astar")
class AStarPlanner(MemoryAStar):
    """A*: every cell ever seen blocked stays blocked in memory."""

    def remember(self, obs: Observation) -> None:
        remember_blocked(self.memory, obs.window, obs.pos[0], obs.pos[1])


@register_planner("sastar")
class SAStarPlanner(MemoryAStar):
    """SA*: cells in view take their current status; cells seen free then blocked are tagged
    stochastic and count as free again once out of view (on every side of the window)."""

    def reset(self, shape: tuple[int, int], goal: Cell) -> None:
        super().reset(shape, goal)
        self.seen_free = np.zeros(shape, np.uint8)
        self.tagged = np.zeros(shape, np.uint8)
        self.previous: Cell = (-1, -1)

    def remember(self, obs: Observation) -> None:
        r, c = obs.pos
        remember_stochastic(
            self.memory, self.seen_free, self.tagged, obs.window, r, c, *self.previous
        )
        self.previous = obs.pos


@register_planner("sastar-study")
class StudySAStarPlanner(SAStarPlanner):
    """SA* as the study's published code has it: tagged stochastic cells are freed only along
    the row just below the window (``remember_stochastic_study``), not on every side; the
    planner that reproduces the study's published SA* row."""

    def remember(self, obs: Observation) -> None:
        r, c = obs.pos
        remember_stochastic_study(
            self.memory, self.seen_free, self.tagged, obs.window, r, c, *self.previous
        )
        self.previous = obs.pos
