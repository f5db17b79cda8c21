"""The dataset page: traces, steps, traversals and arcs per world; the files set aside."""

from __future__ import annotations

import polars as pl

from pipeline.interfaces.report.context import Context
from pipeline.interfaces.report.render import heading, page, para, table


def dataset_page(ctx: Context, worlds: pl.DataFrame, rejects: pl.DataFrame) -> str:
    """Traces, steps, traversals and arcs per world; the files set aside and why."""
    body = heading("Per world") + table(worlds.columns, worlds.rows())
    arcs_total = len(ctx.world.arcs)
    body += para(
        f"World {ctx.world.name}: {arcs_total} arcs, "
        f"{sum(a.type == 'door' for a in ctx.world.arcs.values())} doors, "
        f"{sum(a.type == 'lobby' for a in ctx.world.arcs.values())} lobby arcs."
    )
    body += heading("Rejected and salvaged files")
    if rejects.height:
        body += table(rejects.columns, rejects.rows(), scroll=True)
    else:
        body += para("No file was set aside.")
    return page("Dataset", body)
