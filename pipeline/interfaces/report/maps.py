"""The map as the pages draw it: node positions, the nodes named, the arcs with their weights."""

from __future__ import annotations

from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.context import Context
from pipeline.model.world import World


def node_xy(world: World) -> dict[str, tuple[float, float]]:
    return {n.id: (float(n.x), float(n.y)) for n in world.nodes.values()}


def map_labels(world: World) -> list[str]:
    """Nodes named on the map: all of a small map, the task stops of a large one."""
    return sorted(world.nodes) if len(world.nodes) <= 40 else sorted(set(world.tasks.stops))


def map_arcs(
    ctx: Context, weights: dict[int, float | None], tree_arcs: set[int]
) -> list[svg_map.MapArc]:
    return [
        svg_map.MapArc(
            a.id,
            a.u,
            a.v,
            weights[a.id],
            f"arc-{a.id}.html" if a.id in tree_arcs else "",
            f"{a.type} {a.corridor}",
        )
        for a in sorted(ctx.world.arcs.values(), key=lambda a: a.id)
    ]
