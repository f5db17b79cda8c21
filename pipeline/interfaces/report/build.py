"""Stage 6, report: self-contained HTML pages over a processed dataset and the JSON reports.

``build_report`` writes ``index.html`` and the pages it links into one folder (each page's
builder is a module of ``pages/``). Figures are inline SVG, the CSS is inlined, there is no
script and no external reference: a page opened from disk makes no request. The same data gives
byte-identical pages (no timestamps, sorted iteration, fixed float formatting). Inputs that are
not computed yet (no trained trees, no recovery.json, ...) get a notice naming the command that
makes them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from pipeline.core import paths
from pipeline.core.atomic import write_atomic
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.interfaces.report import viewer
from pipeline.interfaces.report.context import (
    Context,
    dataset_entry,
    health_rows,
    load_trees,
    open_context,
    read_json,
    report_connection,
    root_key,
    run,
)
from pipeline.interfaces.report.pages.arc import arc_page
from pipeline.interfaces.report.pages.arcs import arcs_page
from pipeline.interfaces.report.pages.benefit import benefit_page
from pipeline.interfaces.report.pages.costs import costs_page
from pipeline.interfaces.report.pages.dataset import dataset_page
from pipeline.interfaces.report.pages.day import day_page
from pipeline.interfaces.report.pages.grid import grid_page
from pipeline.interfaces.report.pages.index import index_page
from pipeline.interfaces.report.pages.recovery import recovery_page
from pipeline.interfaces.report.pages.routes import routes_page
from pipeline.interfaces.report.pages.traces import page_name, trace_page, traces_page
from pipeline.interfaces.report.pages.weights import weights_page
from pipeline.interfaces.report.pages.windows import windows_page


def build_report(
    dp: DataPaths | Store,
    out_dir: Path = paths.REPORTS,
    *,
    situations: Sequence[datetime] | None = None,
    recovery: Path = paths.REPORTS / "recovery.json",
    learning: Path = paths.REPORTS / "learning.json",
    grid: Path = paths.REPORTS / "grid.json",
    world: str | None = None,
    key: str | None = None,
) -> list[Path]:
    """Write index.html and every page it links into ``out_dir``; returns the files written.

    ``situations``: local times drawn side by side (default: :func:`~pipeline.interfaces.report.context.default_situations`).
    ``key``: the dataset's key in recovery.json and learning.json (default: the data folder's
    name, as ``make eval`` / ``make learning`` write them).
    Arc pages of arcs that no longer have a tree are removed.
    """
    con = report_connection(dp)
    try:
        ctx = open_context(dp, con, world, situations)
        return _write_pages(ctx, Path(out_dir), recovery, learning, grid, key or root_key(dp))
    finally:
        con.close()


def _write_pages(
    ctx: Context, out: Path, recovery: Path, learning: Path, grid: Path, key: str
) -> list[Path]:
    worlds = run(ctx.con, "report_worlds")
    rejects = run(ctx.con, "report_rejects")
    trees = load_trees(ctx.dp)
    rec, rec_why = dataset_entry(*read_json(recovery), key, "viterbi", recovery)
    lrn, lrn_why = dataset_entry(*read_json(learning), key, "planning_benefit", learning)
    grd, grd_why = read_json(grid)
    health = health_rows(ctx)
    by_trace = {r["trace"]: r for r in health.iter_rows(named=True)} if health is not None else {}
    implausible = [t for t, r in by_trace.items() if not r["plausible"]]  # shown first
    views = viewer.viewer_traces(ctx.dp, ctx.world, implausible)
    extra = {
        "recovery.html": "" if rec else " (not computed yet: make eval)",
        "benefit.html": "" if lrn else " (not computed yet: make learning)",
        "grid.html": "" if grd else " (not computed yet: make grid-study)",
    }
    docs: dict[str, str] = {
        "index.html": index_page(ctx, worlds, extra),
        "dataset.html": dataset_page(ctx, worlds, rejects),
        "recovery.html": recovery_page(
            ctx, rec, rec_why, recovery, health, frozenset(v.trace for v in views)
        ),
        "costs.html": costs_page(ctx),
        "day.html": day_page(ctx),
        "routes.html": routes_page(ctx),
        "weights.html": weights_page(ctx),
        "arcs.html": arcs_page(ctx, run(ctx.con, "report_arcs"), trees),
        "benefit.html": benefit_page(lrn, lrn_why, learning),
        "windows.html": windows_page(ctx),
        "grid.html": grid_page(grd, grd_why, grid),
    }
    for i, (arc, doc) in enumerate(trees.items()):
        if i % 20 == 0:
            print(f"report: arc pages {i}/{len(trees)}", file=sys.stderr, flush=True)
        docs[f"arc-{arc}.html"] = arc_page(ctx, arc, doc)
    docs["traces.html"] = traces_page(views)
    for v in views:
        docs[page_name(v.trace)] = trace_page(v, ctx.world.timezone, by_trace.get(v.trace))
    written = []
    for name, html in docs.items():
        path = out / name
        write_atomic(path, html.encode())
        written.append(path)
    for stale in sorted([*out.glob("arc-*.html"), *out.glob("trace-*.html")]):
        if stale.name not in docs:
            stale.unlink()
    return written
