"""Route planning for the simulated robot: the default planner, exploring routes, route checks."""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timedelta
from itertools import pairwise

import networkx as nx
import numpy as np

from pipeline.core.errors import SitcostError
from pipeline.model.planner import Planner
from pipeline.model.world import World

RoutePlanner = Callable[[World, str, str, datetime], list[int]]

EPOCH = datetime(1970, 1, 1)


class RouteError(SitcostError):
    """A route planner returned something that is not a path from the start to the goal."""


_GRAPHS: dict[str, nx.Graph | nx.DiGraph] = {}


def _arc_graph(world: World) -> nx.Graph | nx.DiGraph:
    """The topological map as a weighted graph: edge weight = arc length (m), attribute arc id.

    Memoised by world hash; of parallel arcs the shorter (then the lower id) is kept. A world
    with one-way arcs gets a directed graph (two-way arcs both ways, one-way arcs u -> v only).
    """
    if world.hash not in _GRAPHS:
        oneway = any(a.oneway for a in world.arcs.values())
        g = nx.DiGraph() if oneway else nx.Graph()
        g.add_nodes_from(sorted(world.nodes))
        for aid in sorted(world.arcs):
            a = world.arcs[aid]
            for u, v in [(a.u, a.v)] + ([(a.v, a.u)] if oneway and not a.oneway else []):
                if not g.has_edge(u, v) or g.edges[u, v]["weight"] > a.length:
                    g.add_edge(u, v, weight=a.length, arc=aid)
        _GRAPHS[world.hash] = g
    return _GRAPHS[world.hash]


_DEFAULT_PLANNERS: dict[str, Planner] = {}


def default_route(world: World, start: str, goal: str, when: datetime) -> list[int]:
    """The default planner: model.planner.Planner with default costs (every weight 1.0), the
    same planner the learning study's default routes come from (memoised by world hash)."""
    if world.hash not in _DEFAULT_PLANNERS:
        _DEFAULT_PLANNERS[world.hash] = Planner(world, None)
    return _DEFAULT_PLANNERS[world.hash].plan(start, goal, when).arcs


@dataclass(frozen=True)
class ExploringRoutes:
    """Shortest paths under arc lengths scaled by lognormal(0, sigma) noise drawn per leg.

    Data collection that always takes the shortest path never learns about the alternatives;
    varied routes give every arc a chance of traversals. The noise of a leg is a function of
    (seed, start, goal, time), so a run stays reproducible.
    """

    sigma: float
    seed: int

    def __call__(self, world: World, start: str, goal: str, when: datetime) -> list[int]:
        g = _arc_graph(world)
        key = [
            self.seed,
            zlib.crc32(start.encode()),
            zlib.crc32(goal.encode()),
            # seconds of the naive local time since 1970: the same key whatever the machine's TZ
            (when - EPOCH) // timedelta(seconds=1),
        ]
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))
        scale = dict(
            zip(sorted(g.edges), rng.lognormal(0.0, self.sigma, g.number_of_edges()), strict=True)
        )

        def length(u: str, v: str, d: dict[str, float]) -> float:
            return float(d["weight"] * scale[(u, v) if (u, v) in scale else (v, u)])

        nodes = nx.shortest_path(g, start, goal, weight=length)
        return [int(g.edges[u, v]["arc"]) for u, v in pairwise(nodes)]


def route_nodes(world: World, start: str, goal: str, route: list[int]) -> list[str]:
    """The nodes a route visits, start first; RouteError unless it is a path start -> goal."""
    nodes = [start]
    for aid in route:
        arc = world.arcs.get(int(aid))
        here = nodes[-1]
        if arc is None or here not in (arc.u, arc.v):
            fault = "unknown arc" if arc is None else f"arc {aid} does not touch node {here}"
            raise RouteError(f"route {route} from {start} to {goal}: {fault}")
        nodes.append(arc.v if here == arc.u else arc.u)
    if nodes[-1] != goal:
        raise RouteError(f"route {route} from {start} ends at {nodes[-1]}, not at goal {goal}")
    return nodes
