"""The path planner with situation-dependent costs (paper section 5): A* over the topological map.

Each time it plans, the planner asks the cost lookup for the weights of every arc in the current
situation, and an arc's cost is its expected travel time in seconds::

    length [m] x 100 / speed [cm/s] x weight + blockage probability x recovery cost [s]

The heuristic is the straight-line distance to the goal at the fastest the map allows, distance
x 100 / speed x min(1, smallest weight in this plan's cost map): every arc is a straight segment
at least as long as the distance between its ends and the blockage term is never negative, so
the heuristic never overestimates (admissible) and A* returns a least-cost route.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from datetime import datetime

import networkx as nx

from pipeline.costs import DEFAULT_WEIGHT, CostLookup, Situation
from pipeline.errors import SitcostError
from pipeline.world import Arc, World


class NoRoute(SitcostError):
    """No route between two nodes (unknown node, disconnected map, or another world)."""


def arc_time_s(arc: Arc, weight: float, speed_cm_s: float) -> float:
    """Expected seconds to traverse ``arc`` at ``speed_cm_s`` with a learned ``weight``.

    Plus the world's blockage probability times its recovery cost (both 0 unless given).
    """
    return arc.length * 100.0 / speed_cm_s * weight + arc.blockage * arc.recovery_s


@dataclass(frozen=True)
class Plan:
    """A route: nodes start first, the arcs between them, expected time, and the costs used."""

    nodes: list[str]
    arcs: list[int]
    expected_s: float
    weights: dict[int, float]
    fallbacks: dict[int, tuple[str, ...]] = field(default_factory=dict)


def arc_graph(world: World) -> nx.Graph:
    """Undirected graph of the map: node attribute ``xy`` (m), edge attribute ``arcs`` (ids).

    Parallel arcs between the same two nodes share an edge; the cheaper one is used.
    """
    g = nx.Graph()
    for n in world.nodes.values():
        g.add_node(n.id, xy=(float(n.x), float(n.y)))
    for a in sorted(world.arcs.values(), key=lambda a: a.id):
        if g.has_edge(a.u, a.v):
            g.edges[a.u, a.v]["arcs"].append(a.id)
        else:
            g.add_edge(a.u, a.v, arcs=[a.id])
    return g


class Planner:
    """A* planner over one world; ``lookup=None`` plans with every weight 1.0."""

    def __init__(self, world: World, lookup: CostLookup | None,
                 speed_cm_s: float | None = None) -> None:
        self.world = world
        self.lookup = lookup
        lo, hi = world.robot.speed_cm_s
        self.speed_cm_s = float(speed_cm_s) if speed_cm_s is not None else (lo + hi) / 2
        self.graph = arc_graph(world)
        self._arc_ids = sorted(world.arcs)

    def situation_weights(self, when: datetime, goal: str, prior_arc: int | None
                          ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        """Weights of every arc (and the lookup's fallbacks) for the situation at ``when``."""
        if self.lookup is None:
            return {a: DEFAULT_WEIGHT for a in self._arc_ids}, {}
        got = self.lookup.weights(Situation(when, self.speed_cm_s, prior_arc, goal),
                                  self._arc_ids)
        return got.weights, got.fallbacks

    def arc_costs(self, weights: dict[int, float]) -> dict[int, float]:
        """Expected seconds per arc for a cost map."""
        return {a: arc_time_s(self.world.arcs[a], weights[a], self.speed_cm_s)
                for a in self._arc_ids}

    def heuristic(self, goal: str, weights: dict[int, float]) -> dict[str, float]:
        """Admissible estimate (s) of the cost from every node to ``goal``."""
        floor = min(1.0, *weights.values()) if weights else 1.0
        gx, gy = self.graph.nodes[goal]["xy"]
        per_m = 100.0 / self.speed_cm_s * floor
        return {n: math.hypot(x - gx, y - gy) * per_m
                for n, (x, y) in self.graph.nodes(data="xy")}

    def plan(self, start: str, goal: str, when: datetime, prior_arc: int | None = -1) -> Plan:
        """The least expected-time route from ``start`` to ``goal`` in the situation at ``when``."""
        for node in (start, goal):
            if node not in self.graph:
                raise NoRoute(f"world {self.world.name}: no node {node!r}")
        weights, fallbacks = self.situation_weights(when, goal, prior_arc)
        cost = self.arc_costs(weights)
        h = self.heuristic(goal, weights)

        def edge_cost(u: str, v: str, d: dict[str, list[int]]) -> float:
            return min(cost[a] for a in d["arcs"])

        try:
            nodes = nx.astar_path(self.graph, start, goal, heuristic=lambda n, _: h[n],
                                  weight=edge_cost)
        except nx.NetworkXNoPath as exc:
            raise NoRoute(f"world {self.world.name}: no route {start} -> {goal}") from exc
        arcs = [min(self.graph.edges[u, v]["arcs"], key=lambda a: (cost[a], a))
                for u, v in itertools.pairwise(nodes)]
        return Plan(nodes, arcs, sum(cost[a] for a in arcs), weights, fallbacks)

    def plan_route(self, world: World, start: str, goal: str, when: datetime) -> list[int]:
        """The simulator's RoutePlanner contract: arc ids from ``start`` to ``goal``."""
        if world.hash != self.world.hash:
            raise NoRoute(f"planner built for world {self.world.name} ({self.world.hash}), "
                          f"asked to plan in {world.name} ({world.hash})")
        return self.plan(start, goal, when).arcs

