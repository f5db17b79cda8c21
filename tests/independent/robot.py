"""A differential-drive robot on a route graph: legs between nodes, turning in place at every
node, driving straight along edges, crawling stop-and-go where a schedule rule is active.

A run is a list of motion segments (turn, drive or stop, each at constant velocity), sampled at
the odometry rate. Its truth is one traversal per edge driven: entry = the moment the robot
leaves the start node (after turning there), exit = the moment it reaches the end node,
weight = (exit - entry) x nominal speed / edge length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tests.independent.graphs import Edge, Graph
from tests.independent.schedule import Schedule, shortest_paths

S = 1_000_000_000


@dataclass(frozen=True)
class Robot:
    speed_m_s: float = 0.5  # nominal driving speed
    turn_rad_s: float = 0.8  # turning in place
    rate_hz: float = 20.0  # odometry, tf and cmd_vel
    goal_wait_s: tuple[float, float] = (2.0, 5.0)  # stopped at a goal before the next leg
    crawl_step_m: float = 1.0  # stop-and-go: about this far between stops


@dataclass
class Run:
    """A run's motion segments and what it did. Times are UTC ns; poses in the map frame."""

    t0: list[int] = field(default_factory=list)  # segment start
    dur: list[int] = field(default_factory=list)  # segment length, ns
    x0: list[float] = field(default_factory=list)
    y0: list[float] = field(default_factory=list)
    yaw0: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    w: list[float] = field(default_factory=list)
    traversals: list[dict[str, Any]] = field(default_factory=list)
    legs: list[dict[str, Any]] = field(default_factory=list)  # goal node, time, route edges

    @property
    def end_ns(self) -> int:
        return self.t0[-1] + self.dur[-1]

    def add(self, t: int, dur: int, x: float, y: float, yaw: float, v: float, w: float) -> int:
        if dur > 0:
            self.t0.append(t)
            self.dur.append(dur)
            self.x0.append(x)
            self.y0.append(y)
            self.yaw0.append(yaw)
            self.v.append(v)
            self.w.append(w)
        return t + dur


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def plan_legs(graph: Graph, rng: np.random.Generator, legs: int) -> tuple[int, list[list[Edge]]]:
    """A start node and ``legs`` legs to random reachable goals (shortest paths by length)."""
    starts = sorted(n for n, out in graph.out_edges().items() if out)
    node = int(starts[rng.integers(len(starts))])
    first = node
    routes: list[list[Edge]] = []
    for _ in range(legs):
        paths = shortest_paths(graph, node)
        goals = sorted(n for n, p in paths.items() if p)
        if not goals:
            break
        goal = int(goals[rng.integers(len(goals))])
        routes.append(paths[goal])
        node = goal
    return first, routes


def drive(
    graph: Graph,
    robot: Robot,
    schedule: Schedule,
    rng: np.random.Generator,
    start_ns: int,
    legs: int,
) -> Run:
    """The run's segments and truth from ``start_ns``: a short wait, then each leg."""
    node, routes = plan_legs(graph, rng, legs)
    run = Run()
    x, y = graph.nodes[node]
    yaw = float(rng.uniform(-math.pi, math.pi))
    t = run.add(start_ns, int(rng.uniform(1.0, 2.0) * S), x, y, yaw, 0.0, 0.0)
    v = robot.speed_m_s
    for route in routes:
        run.legs.append({"goal": route[-1].end, "t_ns": t, "edges": [e.id for e in route]})
        for e in route:
            turn = _wrap(e.heading - yaw)
            if abs(turn) > 1e-6:
                w = math.copysign(robot.turn_rad_s, turn)
                t = run.add(t, int(abs(turn) / robot.turn_rad_s * S), x, y, yaw, 0.0, w)
            yaw = e.heading
            entry = t
            factor, rule = schedule.slowdown(e.id, entry)
            t = _along(run, t, e, x, y, v, factor, robot.crawl_step_m, rng)
            x, y = graph.nodes[e.end]
            run.traversals.append(
                {
                    "edge": e.id,
                    "start_node": e.start,
                    "end_node": e.end,
                    "entry_ns": entry,
                    "exit_ns": t,
                    "length_m": e.length_m,
                    "weight": (t - entry) / S * v / e.length_m,
                    "slowdown": factor,
                    "rule": rule,
                }
            )
        t = run.add(t, int(rng.uniform(*robot.goal_wait_s) * S), x, y, yaw, 0.0, 0.0)
    return run


def _along(
    run: Run,
    t: int,
    e: Edge,
    x: float,
    y: float,
    v: float,
    factor: float,
    step_m: float,
    rng: np.random.Generator,
) -> int:
    """Drive edge ``e`` from its start (x, y): straight at ``v``, or, slowed by ``factor``,
    in ``ceil(L / step_m)`` stretches with stops between them whose total makes the time on the
    edge ``factor`` x L / v."""
    c, s = math.cos(e.heading), math.sin(e.heading)
    if factor <= 1.0:
        return run.add(t, int(e.length_m / v * S), x, y, e.heading, v, 0.0)
    k = max(2, math.ceil(e.length_m / step_m))
    cuts = np.sort(rng.uniform(0.15, 0.85, size=k - 1) + np.arange(k - 1)) / (k - 1) * e.length_m
    bounds = np.concatenate([[0.0], cuts, [e.length_m]])
    stops = rng.dirichlet(np.ones(k - 1)) * (factor - 1.0) * e.length_m / v
    for i in range(k):
        a, b = float(bounds[i]), float(bounds[i + 1])
        t = run.add(t, int((b - a) / v * S), x + a * c, y + a * s, e.heading, v, 0.0)
        if i < k - 1:
            t = run.add(t, int(stops[i] * S), x + b * c, y + b * s, e.heading, 0.0, 0.0)
    return t


@dataclass
class Samples:
    """The run at the odometry rate: true pose and commanded velocity (N,)."""

    t: np.ndarray  # int64 UTC ns
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    w: np.ndarray


def sample(run: Run, rate_hz: float) -> Samples:
    step = int(S / rate_hz)
    t = np.arange(run.t0[0], run.end_ns + 1, step, dtype=np.int64)
    t0 = np.asarray(run.t0, dtype=np.int64)
    seg = np.searchsorted(t0, t, side="right") - 1
    dt = (t - t0[seg]) / S
    dur = np.asarray(run.dur, dtype=np.int64)[seg] / S
    dt = np.minimum(dt, dur)
    v, w = np.asarray(run.v)[seg], np.asarray(run.w)[seg]
    yaw0 = np.asarray(run.yaw0)[seg]
    yaw = yaw0 + w * dt
    x = np.asarray(run.x0)[seg] + v * np.cos(yaw0) * dt
    y = np.asarray(run.y0)[seg] + v * np.sin(yaw0) * dt
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return Samples(t, x, y, yaw, v, w)
