"""nav2_route's route planning, replayed in Python: summed edge scorers, closed edges, Dijkstra.

What navigation2's route server does with a GeoJSON graph (``RoutePlanner``, ``EdgeScorer``,
``TimeScorer``, ``DynamicEdgesScorer`` in nav2_route), for the two scorers a sitcost graph is
meant for:

- an edge that is not ``overridable`` costs its file ``cost``; otherwise the scorers' costs are
  summed, in float32 as the server does;
- TimeScorer: ``metadata[time_tag]`` if it is > 0, else the edge's length over
  ``metadata[speed_tag]`` (else ``max_vel``);
- DynamicEdgesScorer: a closed edge is invalid (not expanded); an adjusted edge adds its last
  adjustment (kept until adjusted again: no reset, no expiry), other edges 0;
- Dijkstra from the start node over directed edges, a node's parent replaced only by a strictly
  cheaper cost; ties are broken by the order nodes entered the queue.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.errors import SitcostError

__all__ = ["NoReplayRoute", "ReplayEdge", "RouteServer"]

_F32 = np.float32


class NoReplayRoute(SitcostError):
    """The replayed route server finds no route (unknown node, or every way closed)."""


@dataclass(frozen=True)
class ReplayEdge:
    """A directed edge as the route server holds it."""

    id: int
    start: int
    end: int
    cost: float
    overridable: bool
    metadata: dict[str, Any]
    length_m: float


@dataclass
class RouteServer:
    """A loaded graph and the DynamicEdgesScorer's state; :meth:`adjust` takes a request."""

    nodes: dict[int, tuple[float, float]]
    edges: list[ReplayEdge]
    time_tag: str = "abs_time_taken"
    speed_tag: str = "abs_speed_limit"
    max_vel: float = 0.5
    closed: set[int] = field(default_factory=set)
    penalties: dict[int, float] = field(default_factory=dict)

    @classmethod
    def load(cls, graph: dict[str, Any], time_tag: str = "abs_time_taken") -> RouteServer:
        """The server holding a GeoJSON route graph (the dict of graph.geojson)."""
        nodes: dict[int, tuple[float, float]] = {}
        lines = []
        for f in graph["features"]:
            p = f["properties"]
            if f["geometry"]["type"] == "Point":
                x, y = f["geometry"]["coordinates"][:2]
                nodes[int(p["id"])] = (float(x), float(y))
            else:
                lines.append(p)
        edges = []
        for p in lines:
            a, b = nodes[int(p["startid"])], nodes[int(p["endid"])]
            edges.append(
                ReplayEdge(
                    int(p["id"]),
                    int(p["startid"]),
                    int(p["endid"]),
                    float(p.get("cost", 0.0)),
                    bool(p.get("overridable", False)),
                    dict(p.get("metadata", {})),
                    math.hypot(b[0] - a[0], b[1] - a[1]),
                )
            )
        return cls(nodes, edges, time_tag=time_tag)

    def adjust(self, request: dict[str, Any]) -> None:
        """DynamicEdgesScorer's service callback: close, open, then set adjustments."""
        self.closed.update(int(e) for e in request["closed_edges"])
        self.closed.difference_update(int(e) for e in request["opened_edges"])
        for a in request["adjust_edges"]:
            self.penalties[int(a["edgeid"])] = float(_F32(a["cost"]))

    def score(self, edge: ReplayEdge) -> float | None:
        """The edge's traversal cost (float32 value), None if a scorer marks it invalid."""
        if not edge.overridable:
            return float(_F32(edge.cost))
        time = _F32(edge.metadata.get(self.time_tag, 0.0))
        if time > 0:
            t = time
        else:
            v = _F32(edge.metadata.get(self.speed_tag, 0.0))
            t = _F32(edge.length_m) / (v if v > 0 else _F32(self.max_vel))
        if edge.id in self.closed:
            return None
        return float(_F32(t) + _F32(self.penalties.get(edge.id, 0.0)))

    def tree(self, start: int) -> dict[int, tuple[ReplayEdge, float]]:
        """Dijkstra from ``start`` over all nodes: node -> (parent edge, integrated cost)."""
        out_edges: dict[int, list[tuple[ReplayEdge, float]]] = {n: [] for n in self.nodes}
        for e in self.edges:
            c = self.score(e)
            if c is not None:
                out_edges[e.start].append((e, c))
        best: dict[int, float] = {start: 0.0}
        parent: dict[int, tuple[ReplayEdge, float]] = {}
        queue: list[tuple[float, int, int]] = [(0.0, 0, start)]
        pushed = 1
        while queue:
            cost, _, node = heapq.heappop(queue)
            if cost != best[node]:
                continue  # a stale entry: the node was reached cheaper
            for e, c in out_edges[node]:
                cand = float(_F32(_F32(cost) + _F32(c)))
                if cand < best.get(e.end, math.inf):
                    best[e.end] = cand
                    parent[e.end] = (e, cand)
                    heapq.heappush(queue, (cand, pushed, e.end))
                    pushed += 1
        return parent

    def route(
        self, start: int, goal: int, tree: dict[int, tuple[ReplayEdge, float]] | None = None
    ) -> tuple[list[ReplayEdge], float]:
        """(edges start -> goal, integrated cost) of the route the server returns."""
        if start not in self.nodes or goal not in self.nodes:
            raise NoReplayRoute(f"no node {start if start not in self.nodes else goal}")
        got = self.tree(start) if tree is None else tree
        if goal != start and goal not in got:
            raise NoReplayRoute(f"no route {start} -> {goal}")
        edges: list[ReplayEdge] = []
        node = goal
        while node != start:
            e, _ = got[node]
            edges.append(e)
            node = e.start
        edges.reverse()
        return edges, (got[goal][1] if edges else 0.0)
