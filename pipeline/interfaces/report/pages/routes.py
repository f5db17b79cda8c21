"""The routes page: default and learned route for a task (figure 17)."""

from __future__ import annotations

from datetime import datetime

from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.context import Context, arc_weights, situation_label, tree_arc_ids
from pipeline.interfaces.report.maps import map_arcs, node_xy
from pipeline.interfaces.report.render import figure, heading, missing, page, para, row, table
from pipeline.model.planner import NoRoute, Plan, Planner, arc_time_s
from pipeline.model.world import World


def _plan_cost(world: World, plan: Plan, weights: dict[int, float], speed: float) -> float:
    """Expected seconds of a plan's arcs under another cost map."""
    return sum(arc_time_s(world.arcs[a], weights[a], speed) for a in plan.arcs)


def _route_tasks(ctx: Context, when: datetime) -> list[tuple[str, str]]:
    """The first two task stops, and the stop pair whose route learning changes most."""
    stops = list(ctx.world.tasks.stops)
    if len(stops) < 2:
        return []
    first = (stops[0], stops[1])
    if ctx.lookup is None:
        return [first]
    default, learned = (
        Planner(ctx.world, None, ctx.speed_cm_s),
        Planner(ctx.world, ctx.lookup, ctx.speed_cm_s),
    )
    best: tuple[float, tuple[str, str]] | None = None
    for a in sorted(stops):
        for b in sorted(stops):
            if a == b:
                continue
            try:
                pd, pl_ = default.plan(a, b, when), learned.plan(a, b, when)
            except NoRoute:
                continue
            gain = learned.route_cost(pd.arcs, when, b) - pl_.expected_s
            if pd.arcs != pl_.arcs and (best is None or gain > best[0] + 1e-9):
                best = (gain, (a, b))
    return [first] if best is None or best[1] == first else [first, best[1]]


def routes_page(ctx: Context) -> str:
    """Default and learned route for a task at the first situation (figure 17)."""
    when = ctx.situations[0]
    if ctx.lookup is None:
        return page("Default and learned routes", missing("the cost lookup", "sitcost train"))
    trees = tree_arc_ids(ctx)
    weights = arc_weights(ctx, when)
    body = para(
        f"Situation {situation_label(when)}, speed {ctx.speed_cm_s:.1f} cm/s. Left: "
        "the route with every weight at the default 1.0 on the default map; right: the "
        "route with the learned weights, on the map by learned cost."
    )
    for start, goal in _route_tasks(ctx, when):
        try:
            pd = Planner(ctx.world, None, ctx.speed_cm_s).plan(start, goal, when)
            pln = Planner(ctx.world, ctx.lookup, ctx.speed_cm_s).plan(start, goal, when)
        except NoRoute as exc:
            body += para(str(exc))
            continue
        default_map = map_arcs(ctx, dict.fromkeys(ctx.world.arcs, 1.0), trees)
        a = svg_map.map_svg(
            node_xy(ctx.world),
            default_map,
            f"(a) default route {start} to {goal}",
            routes=[svg_map.Route("default route", tuple(pd.arcs), "#1f5fd6")],
            label_nodes=[start, goal],
        )
        b = svg_map.map_svg(
            node_xy(ctx.world),
            map_arcs(ctx, weights, trees),
            f"(b) learned route {start} to {goal}",
            routes=[svg_map.Route("learned route", tuple(pln.arcs), "#15a34a")],
            label_nodes=[start, goal],
        )
        learned = Planner(ctx.world, ctx.lookup, ctx.speed_cm_s)
        cost_d = learned.route_cost(pd.arcs, when, goal)
        body += heading(f"{start} to {goal}") + row(figure(a), figure(b))
        body += table(
            ["route", "arcs", "expected s, default costs", "expected s, learned costs"],
            [
                ["default", " ".join(map(str, pd.arcs)), pd.expected_s, cost_d],
                [
                    "learned",
                    " ".join(map(str, pln.arcs)),
                    _plan_cost(ctx.world, pln, dict.fromkeys(ctx.world.arcs, 1.0), ctx.speed_cm_s),
                    pln.expected_s,
                ],
            ],
        )
    return page("Default and learned routes", body)
