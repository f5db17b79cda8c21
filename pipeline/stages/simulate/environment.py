"""The world's dynamics: true-state and sensor draws, obstacles and schedules, a run's first draws."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime

import numpy as np

from pipeline.model.pomdp import (
    FORWARD,
    STOP,
    Model,
)
from pipeline.model.world import World
from pipeline.stages.simulate.pilot import Kinematics

JITTER_SIGMA = 0.1  # lognormal sigma of step durations


def sampled_state(kin: Kinematics, model: Model, action: int, s: int, u: float) -> int:
    """The true next state drawn from `trans[action][s, :]` with the uniform number u."""
    m = model.trans[action]
    lo, hi = int(m.indptr[s]), int(m.indptr[s + 1])
    cum = kin.cum[action][lo:hi]
    j = min(int(np.searchsorted(cum, u * cum[-1], side="right")), hi - lo - 1)
    return int(m.indices[lo + j])


def sampled_obs(true_code: int, sensor_false: float, u: np.ndarray) -> int:
    """An observation drawn from the sensor model with three uniforms u (left, front, right).

    Each feature is right with prob 1 - sensor_false, else one of the two others, evenly.
    """
    parts = [true_code // 9, (true_code // 3) % 3, true_code % 3]
    out = 0
    for f, x in zip(parts, u.tolist(), strict=True):
        if x < sensor_false / 2:
            f = (f + 1) % 3
        elif x < sensor_false:
            f = (f + 2) % 3
        out = out * 3 + f
    return out


@dataclass(frozen=True, eq=False)
class Environment:
    """The run's obstacles: random obstacle arcs (fixed for the run) and the world's schedule.

    A cell's slowdown multiplies the time per metre. Interior cell of arc a: the product of the
    active rules whose area holds a and of a's random obstacle; node cell: the minimum over the
    arcs meeting there (a junction is slow only when all its arcs are).
    """

    world: World
    model: Model
    obstacles: dict[int, float]  # arc id -> slowdown, drawn per run
    _cache: dict[tuple[bool, ...], np.ndarray] = field(default_factory=dict)

    def cell_slowdowns(self, t: datetime) -> np.ndarray:
        """(C,) slowdown of every cell at wall-clock time t."""
        active = tuple(r.active(t) for r in self.world.schedule)
        if active not in self._cache:
            self._cache[active] = self._slowdowns(active)
        return self._cache[active]

    def _slowdowns(self, active: tuple[bool, ...]) -> np.ndarray:
        arc_ids = sorted(self.world.arcs)
        arc_slow = np.array([self.obstacles.get(a, 1.0) for a in arc_ids])
        for rule, on in zip(self.world.schedule, active, strict=True):
            if on:
                inside = np.array([rule.area.contains(self.world.arcs[a]) for a in arc_ids])
                arc_slow = np.where(inside, arc_slow * rule.slowdown, arc_slow)
        pos = {a: i for i, a in enumerate(arc_ids)}
        m = self.model
        per_state = arc_slow[np.array([pos[int(a)] for a in m.state_arc_idx], dtype=np.int64)]
        first = m.cell_state_ptr[:-1]  # the arcs of a cell's first state are the cell's arcs
        starts = m.state_arc_ptr[first]
        counts = m.state_arc_ptr[first + 1] - starts
        out = np.ones(m.n_cells)
        has = counts > 0
        out[has] = np.minimum.reduceat(per_state, starts[has])
        return out


def random_obstacles(world: World, rng: np.random.Generator) -> dict[int, float]:
    """The run's random obstacles: count arcs outside ``exclude``, each with a uniform slowdown."""
    ro = world.random_obstacles
    eligible = [a for a in sorted(world.arcs) if not ro.exclude.contains(world.arcs[a])]
    n = min(ro.count, len(eligible))
    chosen = rng.choice(np.array(eligible, dtype=np.int64), size=n, replace=False)
    slow = rng.uniform(ro.slowdown[0], ro.slowdown[1], size=n)
    return {int(a): round(float(s), 3) for a, s in sorted(zip(chosen, slow, strict=True))}


@dataclass(frozen=True)
class RunDraws:
    """A run's first draws: its commanded speed and its random obstacles."""

    speed_draw: float  # the uniform draw in the robot's speed range, before rounding
    speed_cm_s: float  # commanded: the draw rounded to 0.1 cm/s
    obstacles: dict[int, float]


def run_draws(world: World, rng: np.random.Generator) -> RunDraws:
    """The speed and random obstacles of a run, the first draws of its generator (PCG64(seed)):
    the learning study recomputes them to price a run's route (its control variate)."""
    lo, hi = world.robot.speed_cm_s
    draw = float(rng.uniform(lo, hi))
    return RunDraws(draw, round(draw, 1), random_obstacles(world, rng))


def task_stops(world: World, rng: np.random.Generator, when: datetime | None = None) -> list[str]:
    """The start and the goals of the run: the tour in order, or random distinct-in-a-row legs
    (between the stops of the task rule that holds at local start time ``when``, if any), the
    start drawn from the world's ``starts`` where it names some."""
    t = world.tasks
    if t.kind == "tour":
        return list(t.stops)
    pool = t.stops if when is None else t.stops_at(when)
    first = t.starts or pool
    n_legs = int(rng.integers(t.legs[0], t.legs[1] + 1))
    stops = [first[int(rng.integers(len(first)))]]
    for _ in range(n_legs):
        others = [s for s in pool if s != stops[-1]]
        stops.append(others[int(rng.integers(len(others)))])
    return stops


def step_duration(
    action: int,
    speed_cm_s: float,
    slowdown: float,
    robot_turn_s: float,
    robot_stop_s: float,
    rng: np.random.Generator,
    step_m: float = 1.0,
    turn_quarters: float = 1.0,
) -> float:
    """Seconds one step takes: forward step_m metres (the link ahead) at the commanded speed x
    slowdown x jitter, turn turn_s x turn_quarters (the turn's angle / 90 degrees) x jitter,
    stop stop_s."""
    if action == STOP:
        return robot_stop_s
    jitter = float(rng.lognormal(0.0, JITTER_SIGMA))
    if action == FORWARD:
        return 100.0 * step_m / speed_cm_s * slowdown * jitter
    return robot_turn_s * turn_quarters * jitter
