"""The arcs page: every arc of the world, its events and weights, links to the arcs with a tree."""

from __future__ import annotations

from typing import Any

import polars as pl

from pipeline.interfaces.report.context import Context
from pipeline.interfaces.report.render import bullets, heading, join, link, missing, page, table


def arcs_page(ctx: Context, summary: pl.DataFrame, tree_docs: dict[int, dict[str, Any]]) -> str:
    """Every arc of the world: events, weights, and a link to its page if it has a tree."""
    by_arc = {int(r["arc"]): r for r in summary.iter_rows(named=True)}
    rows = []
    for a in sorted(ctx.world.arcs.values(), key=lambda a: a.id):
        s = by_arc.get(a.id, {})
        doc = tree_docs.get(a.id)
        rows.append(
            [
                a.id,
                a.u,
                a.v,
                a.type,
                a.corridor,
                a.length,
                s.get("events", 0),
                s.get("mean_weight"),
                s.get("median_weight"),
                s.get("p90_weight"),
                doc["chosen"]["leaves"] if doc else None,
            ]
        )
    links = [
        join(
            (
                link(f"arc-{a}.html", f"arc {a}"),
                f": {ctx.world.arcs[a].u if a in ctx.world.arcs else '?'}-"
                f"{ctx.world.arcs[a].v if a in ctx.world.arcs else '?'}, "
                f"{doc['chosen']['leaves']} leaves",
            )
        )
        for a, doc in sorted(tree_docs.items())
    ]
    body = heading("Arcs with a tree")
    body += bullets(links, "arcs") if links else missing("trees", "sitcost train")
    body += heading("Every arc") + table(
        [
            "arc",
            "from",
            "to",
            "type",
            "corridor",
            "length m",
            "traversals",
            "mean weight",
            "median weight",
            "p90 weight",
            "leaves",
        ],
        rows,
        scroll=True,
    )
    return page("Arcs", body)
