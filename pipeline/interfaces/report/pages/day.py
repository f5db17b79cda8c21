"""Through a day: corridor costs every 15 minutes, with the events behind them (figures 16, 20)."""

from __future__ import annotations

from pipeline.interfaces.report import svg
from pipeline.interfaces.report.context import Context, run, tree_arc_ids
from pipeline.interfaces.report.render import figure, heading, missing, page, para, row
from pipeline.studies.learning.findings import corridor_day


def _corridor_arcs(ctx: Context) -> dict[str, list[int]]:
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
    groups = _corridor_arcs(ctx)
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
