"""The training-weights page: the distribution of the traversal weights (figure 18)."""

from __future__ import annotations

from pipeline.interfaces.report import svg
from pipeline.interfaces.report.context import Context, run
from pipeline.interfaces.report.render import figure, missing, page, para

_WEIGHT_BIN = 0.1  # bin width of the training-weight histogram
_WEIGHT_TOP = 5.0  # weights from here up share the last bin


def weights_page(ctx: Context) -> str:
    """Distribution of the training weights (figure 18)."""
    min_events = ctx.lookup.settings.min_events if ctx.lookup and ctx.lookup.settings else 1
    hist = run(
        ctx.con,
        "report_weight_histogram",
        min_events=min_events,
        bin_width=_WEIGHT_BIN,
        top=_WEIGHT_TOP,
    )
    if hist.height == 0:
        return page("Training weights", missing("traversal events", "make process"))
    n_bins = int(hist["bin"].to_numpy().max()) + 1
    counts = [0] * n_bins
    for b, c in hist.select("bin", "events").iter_rows():
        counts[int(b)] = int(c)
    edges = [round(i * _WEIGHT_BIN, 10) for i in range(n_bins + 1)]
    total = sum(counts)
    near = sum(c for i, c in enumerate(counts) if edges[i] >= 0.75 and edges[i + 1] <= 1.25 + 1e-9)
    body = para(
        f"{total} traversal events of the arcs with at least {min_events} events "
        "(as the lookup was trained), in "
        f"bins of {_WEIGHT_BIN:g}; weights of {_WEIGHT_TOP:g} and more share the last bin. "
        f"{near} ({100 * near / total:.1f}%) lie within 0.75-1.25 of the default 1.0."
    )
    body += figure(
        svg.histogram(
            edges,
            counts,
            "Arc cost frequency (training weights)",
            "traversal weight",
            marker=1.0,
            width=900,
            height=320,
        )
    )
    return page("Training weights", body)
