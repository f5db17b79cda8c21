"""Stage 6, report: self-contained HTML pages over a processed dataset and the JSON reports.

``build_report`` writes ``index.html`` and the pages it links into one folder: the dataset,
recovery accuracy, learned costs on the map for a few situations (paper figures 14 and 15),
corridor costs through a day with the events behind them (16 and 20), default and learned routes
(17), the training weights (18), one page per arc with a tree (11 and 12, its CV curve and
events), the planning benefit and learning curve, and the grid testbed if its report exists.

Figures are inline SVG, the CSS is inlined, there is no script and no external reference: a page
opened from disk makes no request. The same data gives byte-identical pages (no timestamps,
sorted iteration, fixed float formatting). Inputs that are not computed yet (no trained trees,
no recovery.json, ...) get a notice naming the command that makes them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import date, datetime, time, timedelta
from pathlib import Path
from typing import Any

import duckdb
import orjson
import polars as pl
from markupsafe import Markup

from pipeline.core import paths
from pipeline.core.atomic import write_atomic
from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.interfaces.report import svg, viewer
from pipeline.interfaces.report.pages import (
    bullets,
    figure,
    heading,
    join,
    link,
    missing,
    notice,
    page,
    para,
    row,
    table,
)
from pipeline.model.clock import DEFAULT_ZONE, local_datetime
from pipeline.model.costs import CostLookup, Situation
from pipeline.model.planner import NoRoute, Plan, Planner, arc_time_s
from pipeline.model.world import World
from pipeline.studies.learning import (
    NEGLIGIBLE_GAIN,
    CurvePoint,
    Gain,
    LoopPoint,
    PlanningBenefit,
    Share,
    corridor_day,
    first_weekday,
    parse_report,
)

EVENT_ROWS = 200  # rows of the events table on a per-arc page
WEIGHT_BIN = 0.1  # bin width of the training-weight histogram
WEIGHT_TOP = 5.0  # weights from here up share the last bin
WEEKDAY_COLOUR, WEEKEND_COLOUR = "#1f77b4", "#d62728"


# ------------------------------------------------------------------------------ context
@dataclass(frozen=True)
class Context:
    """What every page builder reads: the dataset, its world, the lookup, one connection."""

    dp: DataPaths
    con: duckdb.DuckDBPyConnection
    world: World
    lookup: CostLookup | None
    speed_cm_s: float
    first_day: date
    situations: tuple[datetime, ...]
    weights_at: dict[datetime, dict[int, float | None]] = field(default_factory=dict)


def report_connection(dp: DataPaths) -> duckdb.DuckDBPyConnection:
    """The dataset's views (pipeline.formats.db.connect) on one thread, so float sums add in one order."""
    con = db.connect(dp)
    con.execute("set threads = 1")
    return con


def run(con: duckdb.DuckDBPyConnection, name: str, **params: Any) -> pl.DataFrame:
    """Run ``sql/<name>.sql`` on an open connection with ``params`` bound as ``$name``."""
    out: pl.DataFrame = con.sql(db.sql_text(name), params=params or None).pl()
    return out


def read_json(path: Path) -> tuple[dict[str, Any] | None, str]:
    """A JSON report as a dict, or (None, why not): missing, unreadable or not an object."""
    if not path.is_file():
        return None, "missing"
    try:
        doc = orjson.loads(path.read_bytes())
    except (OSError, orjson.JSONDecodeError) as exc:
        return None, f"{path}: not readable JSON ({exc})"
    if not isinstance(doc, dict):
        return None, f"{path}: not a JSON object"
    return doc, ""


def dataset_entry(
    doc: dict[str, Any] | None, why: str, key: str, marker: str, path: Path
) -> tuple[dict[str, Any] | None, str]:
    """The figures of one dataset in a report file keyed by dataset (``sitcost eval --key``).

    A file that is one dataset's report itself (it has the ``marker`` key) is taken whole.
    """
    if doc is None:
        return None, why
    if marker in doc:
        return doc, ""
    entry = doc.get(key)
    if isinstance(entry, dict):
        return entry, ""
    keys = ", ".join(sorted(map(str, doc))) or "none"
    return None, f"{path}: no figures for dataset {key!r} (it has: {keys})"


def json_notice(path: Path, why: str, how: str) -> Markup:
    """The notice for a JSON report that is missing, unreadable or without this dataset."""
    if why == "missing":
        return missing(f"{path.name}", how)
    return notice(why, how)


# ------------------------------------------------------------------------------ situations
def default_situations(world: World, first_day: date) -> tuple[datetime, ...]:
    """The situations drawn side by side, on days of the data's first week.

    The exposition world: the paper's Wednesday 01:05 and Tuesday 09:45. Any other world: the
    strongest rule of its schedule 45 minutes after it starts (wean-lobby: a weekday 12:15),
    and the same day at 09:45 (or, if a rule is in force then, 05:00).
    """
    if world.name == "exposition":
        return (
            datetime.combine(first_weekday(first_day, 2), time(1, 5)),
            datetime.combine(first_weekday(first_day, 1), time(9, 45)),
        )
    if not world.schedule:
        day = first_weekday(first_day, 2)
        return (datetime.combine(day, time(12, 15)), datetime.combine(day, time(9, 45)))
    rule = max(world.schedule, key=lambda r: (r.slowdown, -r.start_s, r.name))
    day = first_weekday(first_day, rule.days[len(rule.days) // 2])
    at = rule.start_s + min(45 * 60, (rule.end_s - rule.start_s) // 2)
    busy = datetime.combine(day, time()) + timedelta(seconds=at)
    calm = datetime.combine(day, time(9, 45))
    if any(r.active(calm) for r in world.schedule):
        calm = datetime.combine(day, time(5, 0))
    return busy, calm


def situation_label(when: datetime) -> str:
    """A situation as the paper names it: 'Wednesday 2024-03-06 01:05'."""
    return when.strftime("%A %Y-%m-%d %H:%M")


def arc_weights(ctx: Context, when: datetime) -> dict[int, float | None]:
    """Learned weight of every arc of the world at ``when`` (None: the lookup has no rows)."""
    if when not in ctx.weights_at:
        arcs = sorted(ctx.world.arcs)
        if ctx.lookup is None:
            ctx.weights_at[when] = dict.fromkeys(arcs)
        else:
            got = ctx.lookup.weights(Situation(when, ctx.speed_cm_s), arcs)
            no_tree = set(got.no_tree)
            ctx.weights_at[when] = {a: None if a in no_tree else got.weights[a] for a in arcs}
    return ctx.weights_at[when]


def node_xy(world: World) -> dict[str, tuple[float, float]]:
    return {n.id: (float(n.x), float(n.y)) for n in world.nodes.values()}


def map_labels(world: World) -> list[str]:
    """Nodes named on the map: all of a small map, the task stops of a large one."""
    return sorted(world.nodes) if len(world.nodes) <= 40 else sorted(set(world.tasks.stops))


def map_arcs(
    ctx: Context, weights: dict[int, float | None], tree_arcs: set[int]
) -> list[svg.MapArc]:
    return [
        svg.MapArc(
            a.id,
            a.u,
            a.v,
            weights[a.id],
            f"arc-{a.id}.html" if a.id in tree_arcs else "",
            f"{a.type} {a.corridor}",
        )
        for a in sorted(ctx.world.arcs.values(), key=lambda a: a.id)
    ]


def tree_arc_ids(ctx: Context) -> set[int]:
    return set(ctx.lookup.tree_arcs()) if ctx.lookup is not None else set()


# ------------------------------------------------------------------------------ pages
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
        ("recovery.html", "Recovery", "recovered traversals against the truth channel"),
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
        ("benefit.html", "Planning benefit", "simulated travel times and the learning curve"),
        ("grid.html", "Grid testbed", "A*, SA*, our planners and the study's rows, per K"),
        ("traces.html", "Trace viewer", "a few traces on the map: true path and belief"),
    ]
    items = [join((link(h, t), ": ", d, extra.get(h, ""))) for h, t, d in pages_]
    body = (
        para(w.description)
        + table(["", "value"], facts)
        + bullets(items)
        + para(
            f"Data root: {ctx.dp.root}. Situations: "
            + "; ".join(situation_label(s) for s in ctx.situations)
            + "."
        )
    )
    return page("Situation-dependent arc costs: report", body)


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
    rows = [[m, *[_num_or_none(doc[m].get(c)) for c in cols]] for m in methods]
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


def _num_or_none(v: object) -> object:
    return v if isinstance(v, int | float) and not isinstance(v, bool) else None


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
                svg.map_svg(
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


def corridor_arcs(ctx: Context) -> dict[str, list[int]]:
    """Per corridor, its non-door arcs that have a tree (the arcs corridor_day averages)."""
    trees = tree_arc_ids(ctx)
    out: dict[str, list[int]] = {}
    for a in sorted(ctx.world.arcs.values(), key=lambda a: a.id):
        if a.id in trees and a.type != "door":
            out.setdefault(a.corridor, []).append(a.id)
    return dict(sorted(out.items()))


def day_page(ctx: Context) -> str:
    """Corridor cost through the day of the first situation, and the events behind it."""
    if ctx.lookup is None:
        return page("Cost through a day", missing("the cost lookup", "sitcost train"))
    day = ctx.situations[0].date()
    rows = corridor_day(ctx.lookup, ctx.world, day, ctx.speed_cm_s)
    groups = corridor_arcs(ctx)
    secs = [_clock_s(r["time"]) for r in rows]
    curves = {c: tuple(zip(secs, [float(r[c]) for r in rows], strict=True)) for c in groups}
    colour = {c: svg.PALETTE[i % len(svg.PALETTE)] for i, c in enumerate(groups)}
    series = [svg.Series(f"corridor {c}", pts, colour[c]) for c, pts in curves.items()]
    ys = [y for pts in curves.values() for _, y in pts]
    title = f"Corridor cost through {day.strftime('%A %Y-%m-%d')}"
    body = para(
        "Mean learned weight over each corridor's arcs that have a tree (doors left "
        "out), every 15 minutes, at the mean commanded speed, goal and prior arc "
        "unknown (the paper's figure 16; figure 20 is the lobby line)."
    )
    body += figure(
        svg.line_chart(
            series, svg.hour_axis(), svg.axis(ys, "weight", [1.0]), title, width=900, height=340
        )
    )
    dow = (day.weekday() + 1) % 7  # events: 0 = Sunday
    panels = []
    for c, arcs in groups.items():
        ev = run(ctx.con, "report_corridor_events", arcs=arcs, day_of_week=dow)
        dots = [
            svg.Dot(float(t), float(w), colour[c], f"arc {a} {svg.clock(t)}: {w:.2f}")
            for a, t, w in ev.select("arc", "ct_s", "weight").iter_rows()
        ]
        y = svg.axis([*(d.y for d in dots), *(p[1] for p in curves[c])], "weight", [1.0])
        chart = svg.line_chart(
            [svg.Series("learned", curves[c], "#222")],
            svg.hour_axis(),
            y,
            f"corridor {c}: learned cost and {ev.height} events",
            dots=dots,
            legend=[("learned", "#222"), ("events", colour[c])],
            width=560,
            height=260,
        )
        panels.append(
            figure(
                chart,
                f"Arcs {', '.join(map(str, arcs))}; traversal events on {day.strftime('%A')}s.",
            )
        )
    body += heading("The events behind each corridor") + row(*panels)
    return page("Cost through a day", body)


def _clock_s(hhmm: str) -> float:
    h, m = hhmm.split(":")
    return float(int(h) * 3600 + int(m) * 60)


def plan_cost(world: World, plan: Plan, weights: dict[int, float], speed: float) -> float:
    """Expected seconds of a plan's arcs under another cost map."""
    return sum(arc_time_s(world.arcs[a], weights[a], speed) for a in plan.arcs)


def route_tasks(ctx: Context, when: datetime) -> list[tuple[str, str]]:
    """The first two task stops, and the stop pair whose route learning changes most."""
    stops = list(ctx.world.tasks.stops)
    if len(stops) < 2:
        return []
    first = (stops[0], stops[1])
    if ctx.lookup is None:
        return [first]
    default, learned = (
        Planner(ctx.world, None, ctx.speed_cm_s),
        Planner(ctx.world, ctx.lookup, ctx.speed_cm_s),
    )
    best: tuple[float, tuple[str, str]] | None = None
    for a in sorted(stops):
        for b in sorted(stops):
            if a == b:
                continue
            try:
                pd, pl_ = default.plan(a, b, when), learned.plan(a, b, when)
            except NoRoute:
                continue
            gain = learned.route_cost(pd.arcs, when, b) - pl_.expected_s
            if pd.arcs != pl_.arcs and (best is None or gain > best[0] + 1e-9):
                best = (gain, (a, b))
    return [first] if best is None or best[1] == first else [first, best[1]]


def routes_page(ctx: Context) -> str:
    """Default and learned route for a task at the first situation (figure 17)."""
    when = ctx.situations[0]
    if ctx.lookup is None:
        return page("Default and learned routes", missing("the cost lookup", "sitcost train"))
    trees = tree_arc_ids(ctx)
    weights = arc_weights(ctx, when)
    body = para(
        f"Situation {situation_label(when)}, speed {ctx.speed_cm_s:.1f} cm/s. Left: "
        "the route with every weight at the default 1.0 on the default map; right: the "
        "route with the learned weights, on the map by learned cost."
    )
    for start, goal in route_tasks(ctx, when):
        try:
            pd = Planner(ctx.world, None, ctx.speed_cm_s).plan(start, goal, when)
            pln = Planner(ctx.world, ctx.lookup, ctx.speed_cm_s).plan(start, goal, when)
        except NoRoute as exc:
            body += para(str(exc))
            continue
        default_map = map_arcs(ctx, dict.fromkeys(ctx.world.arcs, 1.0), trees)
        a = svg.map_svg(
            node_xy(ctx.world),
            default_map,
            f"(a) default route {start} to {goal}",
            routes=[svg.Route("default route", tuple(pd.arcs), "#1f5fd6")],
            label_nodes=[start, goal],
        )
        b = svg.map_svg(
            node_xy(ctx.world),
            map_arcs(ctx, weights, trees),
            f"(b) learned route {start} to {goal}",
            routes=[svg.Route("learned route", tuple(pln.arcs), "#15a34a")],
            label_nodes=[start, goal],
        )
        learned = Planner(ctx.world, ctx.lookup, ctx.speed_cm_s)
        cost_d = learned.route_cost(pd.arcs, when, goal)
        body += heading(f"{start} to {goal}") + row(figure(a), figure(b))
        body += table(
            ["route", "arcs", "expected s, default costs", "expected s, learned costs"],
            [
                ["default", " ".join(map(str, pd.arcs)), pd.expected_s, cost_d],
                [
                    "learned",
                    " ".join(map(str, pln.arcs)),
                    plan_cost(ctx.world, pln, dict.fromkeys(ctx.world.arcs, 1.0), ctx.speed_cm_s),
                    pln.expected_s,
                ],
            ],
        )
    return page("Default and learned routes", body)


def weights_page(ctx: Context) -> str:
    """Distribution of the training weights (figure 18)."""
    min_events = ctx.lookup.settings.min_events if ctx.lookup and ctx.lookup.settings else 1
    hist = run(
        ctx.con,
        "report_weight_histogram",
        min_events=min_events,
        bin_width=WEIGHT_BIN,
        top=WEIGHT_TOP,
    )
    if hist.height == 0:
        return page("Training weights", missing("traversal events", "make process"))
    n_bins = int(hist["bin"].to_numpy().max()) + 1
    counts = [0] * n_bins
    for b, c in hist.select("bin", "events").iter_rows():
        counts[int(b)] = int(c)
    edges = [round(i * WEIGHT_BIN, 10) for i in range(n_bins + 1)]
    total = sum(counts)
    near = sum(c for i, c in enumerate(counts) if edges[i] >= 0.75 and edges[i + 1] <= 1.25 + 1e-9)
    body = para(
        f"{total} traversal events of the arcs with at least {min_events} events "
        "(as the lookup was trained), in "
        f"bins of {WEIGHT_BIN:g}; weights of {WEIGHT_TOP:g} and more share the last bin. "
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


def cv_chart(doc: dict[str, Any]) -> Markup:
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


def events_scatter(ev: pl.DataFrame, arc: int) -> Markup:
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
    body += figure(svg.tree_svg(doc, f"Pruned tree of arc {arc}"))
    if ctx.lookup is not None:
        leaves = ctx.lookup.table.filter(pl.col("arc") == arc).select(
            "leaf", "weight", "events", "sample_weight", "rule"
        )
        body += table(leaves.columns, leaves.rows())
    body += row(figure(cv_chart(doc)), figure(events_scatter(ev, arc)))
    shown = ev.head(EVENT_ROWS)
    body += heading(f"Events ({ev.height}; the first {shown.height} in time order)") + table(
        shown.columns, shown.rows(), scroll=True
    )
    return page(f"Arc {arc}", body)


def benefit_page(doc: dict[str, Any] | None, why: str, path: Path) -> str:
    """Planning benefit, learning curve and held-out errors, from learning.json."""
    if doc is None:
        return page("Planning benefit", json_notice(path, why, "make learning"))
    try:
        rep = parse_report(doc, str(path))
    except SitcostError as exc:
        return page("Planning benefit", json_notice(path, str(exc), "make learning"))
    body = _benefit_parts(rep["planning_benefit"], rep["training"])
    body += _curve_parts(rep["learning_curve"])
    body += _loop_parts(rep["loop_modes"])
    sm = rep["situation_matters"]
    rows = [
        [k, *[_num_or_none(sm[k].get(m)) for m in ("mae", "rmse", "median_relative_error")]]
        for k in ("trees", "lookup", "arc_mean", "hour_of_week_mean")
        if isinstance(sm.get(k), dict)
    ]
    body += (
        heading("Situation matters: held-out traversals")
        + para(
            f"{sm.get('heldout_traversals', '?')} traversals of "
            f"{sm.get('heldout_traces', '?')} held-out traces, predicted by trees "
            f"fitted on {sm.get('train_traces', '?')} traces."
        )
        + table(["predictor", "MAE", "RMSE", "median relative error"], rows)
    )
    ours, paper = rep["summary"]["ours"], rep["summary"]["paper"]
    body += heading("Beside the paper") + table(
        ["figure", "paper", "ours"],
        [[k, _num_or_none(paper.get(k)), _num_or_none(ours.get(k))] for k in sorted(ours)],
    )
    sched = rep["findings"].get("schedule", [])
    if sched:
        body += heading("The schedule as learned") + para(
            "Each rule of the world's schedule: the mean learned weight of its arcs with a tree, "
            "in the middle of its window and six hours away (goal and prior arc unknown)."
        )
        body += table(
            ["rule", "slowdown", "arcs", "inside", "weight", "outside", "weight", "ratio"],
            [
                [
                    r.get("rule"),
                    _num_or_none(r.get("slowdown")),
                    r.get("arcs_with_trees"),
                    r.get("inside", {}).get("when"),
                    _num_or_none(r.get("inside", {}).get("mean_weight")),
                    r.get("outside", {}).get("when"),
                    _num_or_none(r.get("outside", {}).get("mean_weight")),
                    _num_or_none(r.get("ratio")),
                ]
                for r in sched
            ],
        )
    checks = rep["findings"].get("paper", {}).get("checks", {})
    body += heading("The paper's findings")
    body += (
        table(["check", "holds"], [[k, bool(v)] for k, v in sorted(checks.items())])
        if checks
        else para("No check applies to this world (they name the exposition world's corridors).")
    )
    if rep["command"]:
        body += heading("Reproduce") + para(
            f"sitcost --data {rep['dataset']} train "
            + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in sorted(rep["training"].items()))
            + f"; then {rep['command']} ({rep['seconds']} s)."
        )
    return page("Planning benefit and learning curve", body)


def _share_text(share: Share) -> str:
    if share["share"] is None:
        return "no gain"
    ci = share["ci95"]
    return f"{share['share']:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def _gain_text(gain: Gain) -> str:
    lo, hi = gain["ci95"]
    return f"{gain['seconds']:.2f} [{lo:.2f}, {hi:.2f}] ({gain['of_trip']:.2%} of a trip)"


def _benefit_parts(pb: PlanningBenefit, training: dict[str, Any]) -> Markup:
    sim, model = pb["simulation"], pb["true_model"]
    names = [r["planner"] for r in sim["rows"]]
    out = para(
        f"{sim['tasks']} tasks x {sim['runs_per_task']} runs executed in the simulator with the "
        "routes of each planner (common random numbers), and the routes of "
        f"{model['tasks']} tasks priced under the true model (no execution noise). Training: "
        f"trees for arcs with at least {training.get('min_events', '?')} events, prior "
        f"{training.get('prior', '?')!s} for the others. The share is of the oracle's "
        "improvement over default costs, with a 95% bootstrap interval over tasks."
    )
    gains = {"simulated": sim["oracle_gain"], "under the true model": model["oracle_gain"]}
    out += para(
        "The oracle's gain over default costs, seconds per task: "
        + "; ".join(f"{_gain_text(g)} {m}" for m, g in gains.items())
        + "."
    )
    unresolved = [m for m, g in gains.items() if not g["resolved"]]
    if unresolved:
        out += para(
            "No situation-dependent gain to share ("
            + ", ".join(unresolved)
            + f"): the oracle's interval reaches 0 or its gain is under {NEGLIGIBLE_GAIN:.1%} of a "
            "trip, so on this dataset knowing the situation does not change the best routes "
            "measurably, and every share there is a ratio of noise."
        )
    out += figure(
        svg.bar_chart(
            names,
            [float(r["mean_travel_s"]) for r in sim["rows"]],
            "Mean simulated travel time per task",
            "seconds",
            width=760,
        )
    )
    by_model = {r["planner"]: r for r in model["rows"]}
    by_adj = {r["planner"]: r for r in pb["simulation_adjusted"]["rows"]}
    out += table(
        [
            "planner",
            "mean s (sim)",
            "share (sim)",
            "share (sim, adjusted)",
            "mean s (true model)",
            "share (true model)",
        ],
        [
            [
                r["planner"],
                r["mean_travel_s"],
                _share_text(r["share"]),
                _share_text(by_adj[r["planner"]]["share"]) if r["planner"] in by_adj else "",
                by_model[r["planner"]]["mean_travel_s"] if r["planner"] in by_model else None,
                _share_text(by_model[r["planner"]]["share"]) if r["planner"] in by_model else "",
            ]
            for r in sim["rows"]
        ],
    )
    out += para(
        "learned = the lookup's expected weights; learned_flat = the same trees with the paper's "
        "weight 1.0 for arcs without one; cautious / explore = expected weight plus / minus one "
        "standard error; arc_mean and hour_of_week = per-arc (hour-of-week) mean weights. "
        "Share of the learned planner's improvement over the per-arc mean, of the oracle's: "
        + _share_text(pb["situation_dependent_share"])
        + ". Adjusted: the same runs with a "
        + pb["adjustment"]["estimator"]
        + f" (beta {pb['adjustment']['beta']:.3f})."
    )
    out += table(
        ["situation", "runs", *names],
        [
            [r["situation"], r["runs"], *[r["mean_travel_s"].get(k) for k in names]]
            for r in pb["by_situation"]
        ],
    )
    return out


def _loop_parts(points: list[LoopPoint]) -> Markup:
    if not points:
        return Markup("")
    out = heading("The learning loop in each planner mode") + para(
        "The loop from the dataset's first traces, its new runs planned in each mode (the same "
        "runs and seeds for every mode); after each round the lookup is measured with the mean "
        "planner under the true model (share of the oracle's improvement)."
    )
    return out + table(
        ["mode", "round", "traces", "arcs with trees", "share (true model)"],
        [
            [p["mode"], p["round"], p["traces"], p["arcs_with_trees"], _share_text(p["true_model"])]
            for p in points
        ],
    )


def _curve_parts(curve: list[CurvePoint]) -> Markup:
    if not curve:
        return Markup("")
    colours = {"learned": "#15a34a", "learned_flat": "#d62728", "arc_mean": "#1f5fd6"}
    out = heading("Learning curve")
    for measure, label in (("true_model", "under the true model"), ("simulation", "simulated")):
        series = []
        for name, colour in colours.items():
            pts, band = [], []
            for p in curve:
                r = next((r for r in p[measure] if r["planner"] == name), None)  # type: ignore[literal-required]
                if r is None or r["share"]["share"] is None:
                    continue
                pts.append((float(p["traces"]), float(r["share"]["share"])))
                ci = r["share"]["ci95"]
                if ci:
                    band.append((float(p["traces"]), float(ci[0]), float(ci[1])))
            if pts:
                series.append(svg.Series(name, tuple(pts), colour, tuple(band), markers=True))
        if not series:
            continue
        xs = [x for s_ in series for x, _ in s_.points]
        ys = [y for s_ in series for _, y in s_.points] + [
            v for s_ in series for _, lo, hi in s_.band for v in (lo, hi)
        ]
        out += figure(
            svg.line_chart(
                series,
                svg.axis(xs, "training traces", [0.0]),
                svg.axis(ys, "share of the oracle's improvement", [0.0, 1.0]),
                f"Share of the oracle's improvement against training traces, {label}",
                width=700,
                height=320,
            )
        )
    names = [
        r["planner"] for r in curve[0]["true_model"] if r["planner"] not in ("default", "oracle")
    ]
    out += table(
        ["traces", "arcs with trees", "arcs pooled"]
        + [f"{n} (true model)" for n in names]
        + [f"{n} (sim)" for n in names]
        + [f"{n} (sim, adjusted)" for n in names],
        [
            [
                p["traces"],
                p["arcs_with_trees"],
                p["arcs_pooled"],
                *[
                    _share_text(next(r["share"] for r in p["true_model"] if r["planner"] == n))
                    for n in names
                ],
                *[
                    _share_text(next(r["share"] for r in p["simulation"] if r["planner"] == n))
                    for n in names
                ],
                *[
                    _share_text(
                        next(r["share"] for r in p["simulation_adjusted"] if r["planner"] == n)
                    )
                    for n in names
                ],
            ]
            for p in curve
        ],
    )
    return out


def grid_page(doc: dict[str, Any] | None, why: str, path: Path) -> str:
    """Success rate and episode length per planner against K, from grid.json."""
    if doc is None:
        return page("Grid testbed", json_notice(path, why, "make grid-study"))
    rows: dict[tuple[float, str], dict[str, Any]] = {}
    for r in doc.get("summary", []) if isinstance(doc.get("summary"), list) else []:
        if (
            isinstance(r, dict)
            and isinstance(r.get("k"), int | float)
            and isinstance(r.get("planner"), str)
        ):
            rows.setdefault((float(r["k"]), r["planner"]), r)  # one row per versus: keep one
    if not rows:
        return page("Grid testbed", para(f"{path.name} has no summary rows."))
    planners = sorted({p for _, p in rows})
    body = para(
        f"Environment version {doc.get('env_version', '?')}; maps: "
        f"{len(doc.get('maps', []))}; seeds: {doc.get('seeds', '?')}; "
        f"horizon {doc.get('horizon', '?')}. Rows named study-* are the study's "
        "published figures."
    )
    env = doc.get("environment")
    cells = env.get("blocked_cells") if isinstance(env, dict) else None
    if isinstance(cells, dict):
        body += para(
            f"Stochastic obstacles at K = {cells.get('k', '?')}: share of free cells "
            f"ever blocked in an episode {_share(cells.get('ever_blocked_share_of_free_cells'))}"
            f", blocked at one moment "
            f"{_share(cells.get('blocked_at_one_moment_share_of_free_cells'))}."
        )
    figs = []
    for key, label in (("success_rate", "success rate"), ("mean_steps", "mean episode steps")):
        series = []
        for i, p in enumerate(planners):
            pts = tuple(
                sorted(
                    (k, float(r[key]))
                    for (k, q), r in rows.items()
                    if q == p and isinstance(r.get(key), int | float)
                )
            )
            if pts:
                series.append(svg.Series(p, pts, svg.PALETTE[i % len(svg.PALETTE)], markers=True))
        if series:
            xs = [x for s in series for x, _ in s.points]
            ys = [y for s in series for _, y in s.points]
            figs.append(
                figure(
                    svg.line_chart(
                        series,
                        svg.axis(xs, "K (stochastic obstacles)"),
                        svg.axis(ys, label, [0.0]),
                        f"{label} against K",
                        width=560,
                        height=300,
                    )
                )
            )
    body += row(*figs)
    cols = ["k", "planner", "episodes", "success_rate", "mean_steps", "optimal_share"]
    body += table(
        cols,
        [
            [_num_or_none(r.get(c)) if c != "planner" else r.get(c) for c in cols]
            for _, r in sorted(rows.items())
        ],
    )
    checks = (
        ("published_check", "Ours against the study's published planner rows",
         ["k", "planner", "published_planner", "episodes", "success_rate",
          "study_success_rate", "difference", "tolerance", "within_tolerance"]),
        ("target_check", "The headline planner against the study's learned policy",
         ["k", "planner", "episodes", "success_rate", "study_success_rate", "margin",
          "mean_steps", "study_mean_steps", "decisions_per_s"]),
    )  # fmt: skip
    for key, title, cols in checks:
        found = (
            [r for r in doc.get(key, []) if isinstance(r, dict)]
            if isinstance(doc.get(key), list)
            else []
        )
        if found:
            body += heading(title) + table(
                cols, [[_check_cell(r.get(c)) for c in cols] for r in found]
            )
    study = doc.get("study_planners")
    if isinstance(study, dict) and isinstance(study.get("note"), str):
        body += para(study["note"])
    for key, title in GRID_SECTIONS:
        sec = doc.get(key)
        if isinstance(sec, dict) and isinstance(sec.get("rows"), list):
            body += heading(title) + _grid_section(sec)
    body += _grid_choice(doc.get("parameter_choice")) + _grid_speed(doc.get("speed"))
    return page("Grid testbed", body)


GRID_SECTIONS = (
    ("test", "Success rate per K: the headline planners on the test maps"),
    ("ablations", "Success rate per K: the ablations on the test maps"),
    ("train", "Success rate per K off the test maps: training maps"),
    ("procedural", "Success rate per K off the test maps: procedural maps"),
)  # grid.json's evaluations, each drawn as one planner x K table


def _grid_section(sec: dict[str, Any]) -> Markup:
    """One evaluation of grid.json: its setting, then success rate (episodes) per planner x K."""
    rows = [r for r in sec["rows"] if isinstance(r, dict)]
    ks = sorted({r["k"] for r in rows if isinstance(r.get("k"), int)})
    cells = {(r.get("planner"), r.get("k")): r for r in rows}
    planners = [p for p in sec.get("planners", []) if isinstance(p, str)]
    given = sec.get("seeds")
    seeds: dict[str, Any] = given if isinstance(given, dict) else {}
    text = (
        f"{sec.get('note', '')}; {len(sec.get('maps', []))} maps, seeds "
        f"{seeds.get('first', '?')}..{seeds.get('last', '?')}; command: {sec.get('command', '?')}"
    )
    out = []
    for p in planners:
        line: list[object] = [p]
        for k in ks:
            r = cells.get((p, k))
            ok = r is not None and isinstance(r.get("success_rate"), int | float)
            line.append(f"{r['success_rate']:.3f} ({r.get('episodes')})" if ok and r else None)
        out.append(line)
    return para(text) + table(["planner", *(f"K={k}" for k in ks)], out, scroll=True)


def _grid_choice(choice: object) -> Markup:
    """How the parameters were chosen, and whether the search's best is what the planner uses."""
    if not isinstance(choice, dict):
        return Markup("")
    body = heading("Parameter choice (training maps only)") + para(str(choice.get("note", "")))
    conf = choice.get("confirmation")
    if isinstance(conf, dict) and conf.get("chosen") is not None:
        body += para(
            f"Best of the last round: {conf.get('chosen')}; {conf.get('planner')} uses "
            f"{conf.get('planner_parameters')}: "
            f"{'the same' if conf.get('matches') else 'NOT the same'}."
        )
    rounds = [r for r in choice.get("rounds", []) if isinstance(r, dict)]
    rows = [[r.get("round"), str(c.get("config")), c.get("success"), c.get("mean_steps")]
            for r in rounds for c in r.get("configs", []) if isinstance(c, dict)]  # fmt: skip
    if rows:
        body += table(["round", "configuration", "success", "mean steps"], rows, scroll=True)
    return body


def _per_s(v: object) -> str | None:
    return f"{v:,.0f}" if isinstance(v, int | float) and not isinstance(v, bool) else None


def _grid_speed(speed: object) -> Markup:
    """The decisions per second of bench/bench_grid.py, when grid.json has them."""
    if not isinstance(speed, dict) or not isinstance(speed.get("planners"), dict):
        return Markup("")
    rows = [[n, r.get("episodes"), r.get("decisions"), _per_s(r.get("decisions_per_s")),
             _per_s(r.get("decisions_per_s_total")),
             _num_or_none(r.get("expansions_per_decision"))]
            for n, r in speed["planners"].items() if isinstance(r, dict)]  # fmt: skip
    text = f"{speed.get('command', '')}: {speed.get('episodes', '')}; {speed.get('machine', '')}"
    return (
        heading("Decisions per second (one core)")
        + para(text)
        + table(
            [
                "planner",
                "episodes",
                "decisions",
                "dec/s (env excluded)",
                "dec/s (env included)",
                "expansions/decision",
            ],
            rows,
        )
    )


def _share(v: object) -> str:
    return f"{100 * v:.1f}%" if isinstance(v, int | float) and not isinstance(v, bool) else "?"


def _check_cell(v: object) -> object:
    """A check table's cell: numbers and names as they are, a verdict as yes / no, else none."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    return v if isinstance(v, int | float | str) else None


# ------------------------------------------------------------------------------ wiring
def load_trees(dp: DataPaths) -> dict[int, dict[str, Any]]:
    """Every tree file (models/trees/arc-<id>.json) by arc id."""
    out: dict[int, dict[str, Any]] = {}
    for p in sorted(dp.trees.glob("arc-*.json")) if dp.trees.is_dir() else []:
        doc = orjson.loads(p.read_bytes())
        out[int(doc["arc"])] = doc
    return dict(sorted(out.items()))


def dataset_speed_and_day(
    con: duckdb.DuckDBPyConnection, tz: str = DEFAULT_ZONE
) -> tuple[float, date]:
    """The robots' mean commanded speed (cm/s) and the first local day (zone ``tz``) of the data.

    The day never depends on the zone of the machine building the report.
    """
    facts = run(con, "dataset_facts")
    speed = facts["mean_speed_cm_s"][0]
    first = facts["first_ns"][0]
    day = local_datetime(int(first), tz).date() if first is not None else date(2024, 3, 4)
    return (float(speed) if speed is not None else 35.0), day


def build_report(
    dp: DataPaths,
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

    ``situations``: local times drawn side by side (default: :func:`default_situations`).
    ``key``: the dataset's key in recovery.json and learning.json (default: the data folder's
    name, as ``make eval`` / ``make learning`` write them).
    Arc pages of arcs that no longer have a tree are removed.
    """
    con = report_connection(dp)
    try:
        w = dataset_world(dp, world)
        speed, first_day = dataset_speed_and_day(con, w.timezone)
        lookup = CostLookup.load(dp.costs) if dp.costs.is_file() else None
        sits = tuple(situations) if situations else default_situations(w, first_day)
        ctx = Context(dp, con, w, lookup, speed, first_day, sits)
        return _write_pages(ctx, Path(out_dir), recovery, learning, grid, key or dp.root.name)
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
    extra = {
        "recovery.html": "" if rec else " (not computed yet: make eval)",
        "benefit.html": "" if lrn else " (not computed yet: make learning)",
        "grid.html": "" if grd else " (not computed yet: make grid-study)",
    }
    docs: dict[str, str] = {
        "index.html": index_page(ctx, worlds, extra),
        "dataset.html": dataset_page(ctx, worlds, rejects),
        "recovery.html": recovery_page(ctx, rec, rec_why, recovery),
        "costs.html": costs_page(ctx),
        "day.html": day_page(ctx),
        "routes.html": routes_page(ctx),
        "weights.html": weights_page(ctx),
        "arcs.html": arcs_page(ctx, run(ctx.con, "report_arcs"), trees),
        "benefit.html": benefit_page(lrn, lrn_why, learning),
        "grid.html": grid_page(grd, grd_why, grid),
    }
    for i, (arc, doc) in enumerate(trees.items()):
        if i % 20 == 0:
            print(f"report: arc pages {i}/{len(trees)}", file=sys.stderr, flush=True)
        docs[f"arc-{arc}.html"] = arc_page(ctx, arc, doc)
    views = viewer.viewer_traces(ctx.dp)
    docs["traces.html"] = viewer.traces_page(views)
    for v in views:
        docs[viewer.page_name(v.trace)] = viewer.trace_page(v, ctx.world.timezone)
    written = []
    for name, html in docs.items():
        path = out / name
        write_atomic(path, html.encode())
        written.append(path)
    for stale in sorted([*out.glob("arc-*.html"), *out.glob("trace-*.html")]):
        if stale.name not in docs:
            stale.unlink()
    return written
