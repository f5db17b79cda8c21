"""The recovery page: recovered traversals against the truth channel (recovery.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.interfaces.report import svg
from pipeline.interfaces.report.context import Context, json_notice, num_or_none, run
from pipeline.interfaces.report.render import figure, heading, page, para, table


def recovery_page(ctx: Context, doc: dict[str, Any] | None, why: str, path: Path) -> str:
    """Recovery accuracy against ground truth: the paper's method and the naive baseline."""
    if doc is None:
        return page("Recovery accuracy", json_notice(path, why, "make eval"))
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
    return page("Recovery accuracy", body)
