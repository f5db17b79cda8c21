"""The routes-by-window page: a week of the Nav2 route server's DynamicEdges windows, which task
routes change in which window and what each window's request is worth in seconds."""

from __future__ import annotations

from datetime import datetime, time, timedelta

from markupsafe import Markup

from pipeline.core.errors import SitcostError
from pipeline.interfaces.nav2_routes import routes_by_window
from pipeline.interfaces.nav2_windows import export_windows
from pipeline.interfaces.report.context import Context
from pipeline.interfaces.report.render import missing, notice, page, para, table
from pipeline.model import clock

_SHOWN = 6  # changed tasks named per window; the rest are counted


def _week(ctx: Context) -> tuple[datetime, datetime]:
    """Local midnight of the data's first day and a week after it."""
    start = datetime.combine(ctx.first_day, time())
    return start, start + timedelta(days=7)


def _changed(names: list[str]) -> str:
    shown = ", ".join(names[:_SHOWN])
    return shown + (f" and {len(names) - _SHOWN} more" if len(names) > _SHOWN else "")


def windows_page(ctx: Context) -> str:
    """Routes by window over the data's first week (``sitcost nav2 windows``)."""
    title = "Routes by window"
    if ctx.lookup is None:
        return page(title, missing("the cost lookup", "make train"))
    start, end = _week(ctx)
    tz = ctx.world.timezone
    try:
        export = export_windows(
            ctx.world, ctx.lookup, clock.utc_ns(start, tz), clock.utc_ns(end, tz), ctx.speed_cm_s
        )
        doc = routes_by_window(ctx.world, export)
    except SitcostError as exc:
        return page(
            title, notice(f"no windows for this site ({exc})", "see docs/nav2-live-costs.md")
        )
    rows = doc["windows"]
    body = para(
        f"The week from {start:%a %Y-%m-%d} ({tz}) as sitcost nav2 windows cuts it for the "
        f"route server: {len(rows)} windows, each a complete DynamicEdges request whose "
        "adjustments bring every edge to its learned expected time. Tasks: every ordered pair "
        f"of the site's task stops that a route joins ({doc['tasks']})."
    )
    body += para(doc["summary"])
    moving = [r for r in rows if r["changed"]]
    if moving:
        body += table(
            ["from (local)", "to", "hours", "routes changed", "off nominal", "s/task vs nominal",
             "s/task vs previous window"],
            [
                [r["start"][:16], r["end"][:16], f"{r['hours']:.2f}",
                 f"{len(r['changed'])}: {_changed(r['changed'])}", r["off_nominal"],
                 f"{r['saved_s_per_task']:.2f}", f"{r['saved_vs_previous_s_per_task']:.2f}"]
                for r in moving
            ],
            scroll=True,
        )  # fmt: skip
    body += para(
        "s/task vs nominal: seconds per task the window's routes save against the routes of "
        "nominal times, both priced at the window's costs; vs previous window: what sending "
        "this window's request saves over keeping the previous window's costs."
    )
    return page(title, Markup(body))
