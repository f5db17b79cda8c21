"""What the windows give a route server: checks against the static export and our planner, and
the routes by window for the report.

All three replay the route server (:mod:`pipeline.model.route_replay`) loaded with the windows'
graph after the window's request:

- :func:`check_instants`: at random instants, nominal + adjustment against the instant's static
  export edge by edge, and the replay's route against our planner's for a random task, priced
  as the export prices (goal and prior arc unknown); and where our planner, pricing each arc
  with its goal and the arc before it, would choose another route, how often and what the
  replay's route costs it;
- :func:`routes_by_window`: which task routes change from window to window, and what each
  window's routes save in seconds against the nominal routes (every weight 1).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from datetime import datetime
from typing import Any

import numpy as np

from pipeline.interfaces.nav2_windows import LiveExport, edge_costs, window_graph
from pipeline.model import clock
from pipeline.model.costs import CostLookup, Situation
from pipeline.model.planner import ArcWeights, Planner
from pipeline.model.route_replay import ReplayEdge, RouteServer
from pipeline.model.world import World

__all__ = ["ExportPricedPlanner", "check_instants", "routes_by_window", "task_nodes"]

SAME_COST = 1e-5  # relative: two routes this close in cost are a tie, not a disagreement


class ExportPricedPlanner(Planner):
    """Our planner pricing every arc as ``sitcost nav2 --when`` does: goal and prior arc unknown."""

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        return super().situation_weights(when, None, None)  # type: ignore[arg-type]

    def arc_weights(self, when: datetime, goal: str, prior_arc: int | None) -> ArcWeights:
        return super().arc_weights(when, None, None)  # type: ignore[arg-type]


def task_nodes(world: World) -> list[str]:
    """The nodes tasks go between: the world's stops, its task rules' and its start nodes."""
    t = world.tasks
    names = set(t.stops) | set(t.starts) | {s for r in t.when for s in r.stops}
    return sorted(n for n in names if n in world.nodes)


def _node_index(graph: dict[str, Any]) -> dict[str, int]:
    """Node name -> graph id (the first feature of a name: aliases come after)."""
    out: dict[str, int] = {}
    for f in graph["features"]:
        if f["geometry"]["type"] == "Point":
            out.setdefault(f["properties"]["metadata"]["name"], int(f["properties"]["id"]))
    return out


def _arcs(edges: list[ReplayEdge]) -> list[int]:
    return [int(e.metadata["arc"]) for e in edges]


def _server(export: LiveExport, i: int) -> RouteServer:
    server = RouteServer.load(export.graph)
    server.adjust(export.requests[i])
    return server


def check_instants(
    world: World,
    lookup: CostLookup,
    export: LiveExport,
    speed_cm_s: float,
    n: int = 1000,
    seed: int = 0,
) -> dict[str, Any]:
    """The figures of ``n`` random instants of the export's range (one random task each).

    ``max_rel_error``: the largest |nominal + adjustment - export| / export over all edges and
    instants; ``same_route``: share of tasks whose replayed route is our export-priced planner's
    (``same_cost``: or a tie of equal cost; ``max_gap_s``: the largest difference in our
    planner's seconds between a replayed route and its own where they differ); ``prior_arc``: tasks where the planner with its
    full pricing (goal known, prior arc of each arc) routes otherwise, and the seconds the
    replay's route costs under that pricing.
    """
    rng = np.random.default_rng(seed)
    t0, t1 = export.windows[0].start_ns, export.windows[-1].end_ns
    starts = [w.start_ns for w in export.windows]
    names = sorted(world.nodes)
    ids = _node_index(export.graph)
    plain = ExportPricedPlanner(world, lookup, speed_cm_s)
    full = Planner(world, lookup, speed_cm_s)
    worst, same, tie, differ, lost, tie_gap = 0.0, 0, 0, 0, [], 0.0
    for t in sorted(int(x) for x in rng.integers(t0, t1, size=n)):
        i = bisect.bisect_right(starts, t) - 1
        when = clock.local_datetime(t, world.timezone)
        w = lookup.weights(Situation(when, speed_cm_s), sorted(world.arcs)).weights
        want = edge_costs(window_graph(world, w, speed_cm_s))
        adj = {a["edgeid"]: a["cost"] for a in export.requests[i]["adjust_edges"]}
        for e, c in want.items():
            got = export.nominal[e] + adj.get(e, 0.0)
            worst = max(worst, abs(got - c) / c)
        a, b = rng.choice(len(names), size=2, replace=False)
        start, goal = names[a], names[b]
        edges, _ = _server(export, i).route(ids[start], ids[goal])
        replay = _arcs(edges)
        ours = plain.plan(start, goal, when, prior_arc=None)
        if replay == ours.arcs:
            same += 1
        else:
            gap = abs(plain.route_cost(replay, when, goal, None) - ours.expected_s)
            tie_gap = max(tie_gap, gap)
            tie += gap <= SAME_COST * ours.expected_s
        best = full.plan(start, goal, when)
        if best.arcs != replay:
            cost = full.route_cost(replay, when, goal) - best.expected_s
            if cost > SAME_COST * best.expected_s:
                differ += 1
                lost.append(cost)
    return {
        "instants": n,
        "max_rel_error": worst,
        "same_route": same / n,
        "same_cost": (same + tie) / n,
        "max_gap_s": tie_gap,
        "prior_arc": {
            "tasks_routed_otherwise": differ,
            "share": differ / n,
            "mean_s_lost_when_otherwise": float(np.mean(lost)) if lost else 0.0,
            "max_s_lost": float(max(lost, default=0.0)),
            "mean_s_lost_per_task": float(sum(lost) / n),
        },
    }


def _routes(
    server: RouteServer, ids: dict[str, int], pairs: Iterable[tuple[str, str]]
) -> dict[tuple[str, str], list[int]]:
    """The replayed route (edge ids) of every task."""
    trees: dict[str, dict[int, tuple[ReplayEdge, float]]] = {}
    out = {}
    for s, g in pairs:
        if s not in trees:
            trees[s] = server.tree(ids[s])
        edges, _ = server.route(ids[s], ids[g], trees[s])
        out[s, g] = [e.id for e in edges]
    return out


def _scores(server: RouteServer) -> dict[int, float]:
    """Edge id -> the server's cost of it (an invalid edge: infinite)."""
    out = {}
    for e in server.edges:
        c = server.score(e)
        out[e.id] = float("inf") if c is None else c
    return out


def _priced(scores: dict[int, float], edge_ids: list[int]) -> float:
    return sum(scores[e] for e in edge_ids)


def _worse(
    scores: dict[int, float],
    old: dict[tuple[str, str], list[int]],
    new: dict[tuple[str, str], list[int]],
    cost: dict[tuple[str, str], float],
) -> list[tuple[str, str]]:
    """Tasks whose ``old`` route costs more than their ``new`` one (``cost``) at ``scores``."""
    return [
        p
        for p in new
        if old[p] != new[p] and _priced(scores, old[p]) - cost[p] > SAME_COST * cost[p]
    ]


def routes_by_window(world: World, export: LiveExport) -> dict[str, Any]:
    """Which task routes change when, and what each window's routes are worth.

    Tasks are the ordered pairs of :func:`task_nodes` that a route joins. Per window: ``changed``, the tasks whose
    route of the window before now costs more than their new route (a route swapped for one of
    equal cost is no change); ``off_nominal``, the tasks not on their nominal route (every
    weight 1); ``saved_s``, seconds per task the window's routes save against the nominal
    routes, both priced with the window's costs; ``saved_vs_previous_s_per_task``, what the
    window's request is worth over keeping the previous window's costs (its routes priced with
    this window's costs). ``route_changes`` = 0 says that no route
    ever changes: the learned costs then change the expected times, never the routes.
    """
    ids = _node_index(export.graph)
    stops = task_nodes(world)
    nominal = RouteServer.load(export.graph)
    trees = {s: nominal.tree(ids[s]) for s in stops}
    pairs = [(s, g) for s in stops for g in stops if s != g and ids[g] in trees[s]]
    base = _routes(nominal, ids, pairs)
    rows = []
    prev: dict[tuple[str, str], list[int]] | None = None
    changes = 0
    for i, w in enumerate(export.windows):
        server = _server(export, i)
        got = _routes(server, ids, pairs)
        scores = _scores(server)
        cost = {p: _priced(scores, got[p]) for p in pairs}
        changed = [] if prev is None else _worse(scores, prev, got, cost)
        off = _worse(scores, base, got, cost)
        saved = sum(_priced(scores, base[p]) - cost[p] for p in off)
        kept = 0.0 if prev is None else sum(_priced(scores, prev[p]) - cost[p] for p in changed)
        changes += len(changed)
        rows.append(
            {
                "start": clock.local_iso(w.start_ns, world.timezone),
                "end": clock.local_iso(w.end_ns, world.timezone),
                "hours": (w.end_ns - w.start_ns) / 3.6e12,
                "changed": [f"{s}->{g}" for s, g in changed],
                "off_nominal": len(off),
                "saved_s_per_task": saved / len(pairs) if pairs else 0.0,
                "saved_vs_previous_s_per_task": kept / len(pairs) if pairs else 0.0,
            }
        )
        prev = got
    return {
        "tasks": len(pairs),
        "route_changes": changes,
        "summary": _summary(len(pairs), changes, rows),
        "windows": rows,
    }


def _summary(tasks: int, changes: int, rows: list[dict[str, Any]]) -> str:
    """One plain sentence for the report: what the windows change, or that they change none."""
    if not tasks:
        return "No task joins two of the site's stops: no routes to compare."
    if changes == 0 and all(r["off_nominal"] == 0 for r in rows):
        return (
            f"No route ever changes: over {len(rows)} windows, all {tasks} tasks keep their "
            "nominal routes; the learned costs change the expected times, not the routes."
        )
    best = max(rows, key=lambda r: r["saved_s_per_task"])
    moving = sum(bool(r["changed"]) for r in rows)
    return (
        f"{changes} route changes in {moving} of {len(rows)} windows over {tasks} tasks; "
        f"the window from {best['start'][:16]} saves the most, "
        f"{best['saved_s_per_task']:.2f} s per task against the nominal routes."
    )
