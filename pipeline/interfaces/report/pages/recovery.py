"""The recovery page: recovered traversals against the truth channel (recovery.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import polars as pl
from markupsafe import Markup

from pipeline.interfaces.report import svg
from pipeline.interfaces.report.context import Context, json_notice, num_or_none, run
from pipeline.interfaces.report.pages.traces import page_name
from pipeline.interfaces.report.render import figure, heading, link, page, para, table


def recovery_page(
    ctx: Context,
    doc: dict[str, Any] | None,
    why: str,
    path: Path,
    health: pl.DataFrame | None = None,
    viewers: frozenset[str] = frozenset(),
) -> str:
    """Recovery accuracy against ground truth (the paper's method and the naive baseline), and
    each trace's recovery health without it (``health``: sql/report_health.sql's rows; the
    traces in ``viewers`` link to their viewer pages)."""
    if doc is None:
        return page(
            "Recovery accuracy",
            json_notice(path, why, "make eval") + _health_parts(health, viewers),
        )
    methods = [m for m in ("viterbi", "viterbi_majority", "naive") if isinstance(doc.get(m), dict)]
    cols = [
        "recovered",
        "matched",
        "precision",
        "recall",
        "f1",
        "median_weight_error",
        "p90_weight_error",
    ]
    rows = [[m, *[num_or_none(doc[m].get(c)) for c in cols]] for m in methods]
    body = para(
        f"{doc.get('traces', '?')} traces with the truth channel, "
        f"{doc.get('true_traversals', '?')} true traversals. A recovered traversal "
        "matches a true one on the same arc whose time overlaps it; weight errors are "
        "relative to the true weight."
    )
    body += table(["method", *cols], rows)
    if methods:
        labels = [f"{m} {k}" for m in methods for k in ("precision", "recall", "f1")]
        vals = [float(doc[m].get(k) or 0.0) for m in methods for k in ("precision", "recall", "f1")]
        colours = [svg.PALETTE[i // 3] for i in range(len(labels))]
        body += figure(
            svg.bar_chart(
                labels,
                vals,
                "Recovery against the truth channel",
                "share",
                value_fmt="{:.3f}",
                colours=colours,
                width=640,
            )
        )
    per_arc = run(ctx.con, "report_recovery_arcs")
    if per_arc.height:
        body += heading("Per arc") + table(per_arc.columns, per_arc.rows(), scroll=True)
    return page("Recovery accuracy", body + _health_parts(health, viewers))


def _health_parts(health: pl.DataFrame | None, viewers: frozenset[str]) -> Markup:
    """How far each trace's recovery can be trusted without ground truth: overlaps, traversals
    faster than possible, the moving time explained, the route server's agreement."""
    if health is None:
        return Markup("")
    out = heading("Recovery health without ground truth")
    if health.height == 0:
        return out + para("No trace has a recovery health row yet (make process writes them).")
    bad = health.filter(~pl.col("plausible"))
    out += para(
        f"{health.height} recovered traces; {bad.height} implausible (listed first): two "
        "traversals at once, a traversal faster than twice the robot's top speed, under 80% of "
        "the moving time inside a traversal, or the route server (where the bag records it) "
        f"agreeing on under 90%. Overlap in all: {float(health['overlap_s'].sum()):.1f} s; "
        f"traversals too fast: {int(health['n_too_fast'].sum())}. A trace with a viewer page "
        "links to it."
    )
    rows = [
        [
            link(page_name(r["trace"]), r["trace"]) if r["trace"] in viewers else r["trace"],
            *[r[c] for c in health.columns if c != "trace"],
        ]
        for r in health.iter_rows(named=True)
    ]
    return out + table(health.columns, rows, scroll=True)
