"""One page per arc with a tree: the pruned tree, its leaves, CV curve and events (figures 11, 12)."""

from __future__ import annotations

from typing import Any

import polars as pl
from markupsafe import Markup

from pipeline.interfaces.report import svg, svg_tree
from pipeline.interfaces.report.context import Context, run
from pipeline.interfaces.report.render import figure, heading, page, para, row, table

_EVENT_ROWS = 200  # rows of the events table on a per-arc page


WEEKDAY_COLOUR, WEEKEND_COLOUR = "#1f77b4", "#d62728"


def _cv_chart(doc: dict[str, Any]) -> Markup:
    """Mean +- std of the CV error against tree size, the chosen size marked (or a notice)."""
    cv = doc.get("cv", {})
    if not cv.get("folds"):
        return para("No cross-validation: the tree has a single leaf candidate.")
    pts = sorted(zip(cv["leaves"], cv["mean_mse"], cv["std_mse"], strict=True))
    series = svg.Series(
        "mean CV error",
        tuple((float(n), float(m)) for n, m, _ in pts),
        "#1f77b4",
        band=tuple((float(n), max(m - s, 0.0), m + s) for n, m, s in pts),
        markers=True,
    )
    ys = [v for _, m, s in pts for v in (max(m - s, 0.0), m + s)]
    chosen = float(doc["chosen"]["leaves"])
    return svg.line_chart(
        [series],
        svg.axis([p[0] for p in pts], "leaves", [1.0]),
        svg.axis(ys, "held-out MSE"),
        f"{cv['folds']}-fold cross-validation ({doc['params']['rule']})",
        markers=[svg.Marker(chosen, f"chosen: {int(chosen)} leaves", "#c0262d")],
        legend=[("mean CV error", "#1f77b4"), ("+- 1 std", "#a9c8e6")],
        width=620,
        height=300,
    )


def _events_scatter(ev: pl.DataFrame, arc: int) -> Markup:
    """Weight against time of day of an arc's traversals, weekdays and weekends apart."""
    tr = ev.filter(pl.col("kind") == "traversal")
    dots = [
        svg.Dot(float(t), float(w), WEEKEND_COLOUR if we else WEEKDAY_COLOUR, f"{e}: {w:.2f}")
        for t, w, we, e in tr.select("ct_s", "weight", "weekend", "entry").iter_rows()
    ]
    y = svg.axis([d.y for d in dots], "weight", [0.0, 1.0])
    return svg.line_chart(
        [],
        svg.hour_axis(),
        y,
        f"arc {arc}: {len(dots)} traversals",
        dots=dots,
        legend=[("weekday", WEEKDAY_COLOUR), ("weekend", WEEKEND_COLOUR)],
        width=620,
        height=300,
    )


def arc_page(ctx: Context, arc: int, doc: dict[str, Any]) -> str:
    """One arc: its pruned tree, the leaves as the lookup holds them, CV curve and events."""
    a = ctx.world.arcs.get(arc)
    where = (
        f"{a.u} to {a.v}, {a.type}, corridor {a.corridor}, {a.length} m"
        if a
        else "not in the world"
    )
    ev = run(ctx.con, "report_arc_events", arc=arc, tz=ctx.world.timezone)
    ch = doc["chosen"]
    body = para(
        f"Arc {arc}: {where}. {doc['events']} training events; the pruned tree has "
        f"{ch['nodes']} nodes and {ch['leaves']} leaves (alpha {ch['alpha']:.4g}). "
        "Splits go left (yes) when the condition holds; w = sample-weighted mean "
        "weight, n = events."
    )
    body += figure(svg_tree.tree_svg(doc, f"Pruned tree of arc {arc}"))
    if ctx.lookup is not None:
        leaves = ctx.lookup.table.filter(pl.col("arc") == arc).select(
            "leaf", "weight", "events", "sample_weight", "rule"
        )
        body += table(leaves.columns, leaves.rows())
    body += row(figure(_cv_chart(doc)), figure(_events_scatter(ev, arc)))
    shown = ev.head(_EVENT_ROWS)
    body += heading(f"Events ({ev.height}; the first {shown.height} in time order)") + table(
        shown.columns, shown.rows(), scroll=True
    )
    return page(f"Arc {arc}", body)
