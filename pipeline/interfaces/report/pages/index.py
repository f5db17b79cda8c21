"""The overview page: what the dataset holds and what each page shows."""

from __future__ import annotations

import polars as pl

from pipeline.interfaces.report.context import Context, root_name, situation_label, tree_arc_ids
from pipeline.interfaces.report.render import bullets, join, link, page, para, table


def index_page(ctx: Context, worlds: pl.DataFrame, extra: dict[str, str]) -> str:
    """The overview: what the dataset holds and what each page shows."""
    w = ctx.world
    facts = [
        ("world", w.name),
        ("nodes", len(w.nodes)),
        ("arcs", len(w.arcs)),
        ("arcs with a tree", len(tree_arc_ids(ctx)) if ctx.lookup else "not trained"),
        ("traces", int(worlds["traces"].sum()) if worlds.height else 0),
        ("traversal events", int(worlds["traversals"].sum()) if worlds.height else 0),
        ("mean commanded speed, cm/s", ctx.speed_cm_s),
    ]
    pages_ = [
        ("dataset.html", "Dataset", "traces, steps, traversals, arcs, rejected files and why"),
        (
            "recovery.html",
            "Recovery",
            "recovered traversals against the truth channel, and their health without it",
        ),
        (
            "costs.html",
            "Learned costs",
            "the map by learned cost in a few situations (figures 14, 15)",
        ),
        (
            "day.html",
            "Through a day",
            "corridor costs through a day, with the events behind them (figures 16, 20)",
        ),
        ("routes.html", "Routes", "default and learned route for a task (figure 17)"),
        ("weights.html", "Training weights", "distribution of the training weights (figure 18)"),
        (
            "arcs.html",
            "Arcs",
            "one page per arc with a tree: tree, CV curve, events (figures 11, 12)",
        ),
        (
            "benefit.html",
            "Planning benefit",
            "seconds saved per task against default costs, and the learning curve",
        ),
        (
            "windows.html",
            "Routes by window",
            "a week of the Nav2 route server's cost windows: which routes change when",
        ),
        ("grid.html", "Grid testbed", "A*, SA*, our planners and the study's rows, per K"),
        (
            "traces.html",
            "Trace viewer",
            "a few traces and bags on the map: belief, true path and the recovered traversals",
        ),
    ]
    items = [join((link(h, t), ": ", d, extra.get(h, ""))) for h, t, d in pages_]
    body = (
        para(w.description)
        + table(["", "value"], facts)
        + bullets(items)
        + para(
            f"Data root: {root_name(ctx.dp)}. Situations: "
            + "; ".join(situation_label(s) for s in ctx.situations)
            + "."
        )
    )
    return page("Situation-dependent arc costs: report", body)
