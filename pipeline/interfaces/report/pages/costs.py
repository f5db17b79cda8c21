"""The learned-costs page: the map by learned cost class in a few situations (figures 14, 15)."""

from __future__ import annotations

from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.context import Context, arc_weights, situation_label, tree_arc_ids
from pipeline.interfaces.report.maps import map_arcs, map_labels, node_xy
from pipeline.interfaces.report.render import figure, heading, missing, page, para, row, table


def costs_page(ctx: Context) -> str:
    """The map by learned cost class, one panel per situation (figures 14 and 15)."""
    if ctx.lookup is None:
        return page("Learned costs on the map", missing("the cost lookup", "sitcost train"))
    trees = tree_arc_ids(ctx)
    figs = []
    for when in ctx.situations:
        weights = arc_weights(ctx, when)
        expensive = sum(w is not None and w >= 1.25 for w in weights.values())
        figs.append(
            figure(
                svg_map.map_svg(
                    node_xy(ctx.world),
                    map_arcs(ctx, weights, trees),
                    situation_label(when),
                    label_nodes=map_labels(ctx.world),
                ),
                f"{expensive} arcs at least slightly more expensive than default.",
            )
        )
    body = para(
        "Each arc is drawn by its learned weight relative to the default 1.0 at the "
        f"mean commanded speed {ctx.speed_cm_s:.1f} cm/s, goal and prior arc unknown. "
        "Classes as in the paper: about default below 1.25, slightly more expensive "
        "1.25-1.75, somewhat 1.75-2.5, much more above 2.5. Arcs with a tree link to "
        "their page."
    )
    body += row(*figs)
    rows = []
    for arc in sorted(ctx.world.arcs.values(), key=lambda a: a.id):
        ws = [arc_weights(ctx, s).get(arc.id) for s in ctx.situations]
        rows.append([arc.id, arc.u, arc.v, arc.type, arc.corridor, *ws])
    body += heading("Weights per arc") + table(
        ["arc", "from", "to", "type", "corridor", *[situation_label(s) for s in ctx.situations]],
        rows,
        scroll=True,
    )
    return page("Learned costs on the map", body)
