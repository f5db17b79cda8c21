"""Trace viewer pages: the list of traces shown, and one trace on its map with the traversals
recovered from it beside its true path and its belief."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from markupsafe import Markup

from pipeline.interfaces.report import svg, svg_map, svg_spans
from pipeline.interfaces.report.render import (
    bullets,
    figure,
    heading,
    join,
    link,
    page,
    para,
    table,
)
from pipeline.interfaces.report.viewer import VIEWER_TRACES, Recovered, TraceView
from pipeline.model.clock import local_iso

# colours no map line uses (arcs: grey corridors, blue doors, purple lobby, cost classes)
_CLOUD_COLOURS = ("#2ca02c", "#ff7f0e", "#17becf", "#bcbd22")
_LANE_COLOURS = ("#d62728", "#9467bd")  # the timeline's bars, alternating along a lane


def page_name(trace: str) -> str:
    return f"trace-{trace}.html"


def lanes(events: Sequence[Recovered]) -> list[int]:
    """A timeline lane per event (in the order given, by entry time): the first lane whose last
    event has ended, so that events that overlap in time never share one."""
    ends: list[int] = []
    out = []
    for e in events:
        lane = next((i for i, end in enumerate(ends) if end <= e.entry_ns), len(ends))
        if lane == len(ends):
            ends.append(e.exit_ns)
        else:
            ends[lane] = e.exit_ns
        out.append(lane)
    return out


def covered_ns(events: Sequence[Recovered], at_least: int) -> int:
    """Nanoseconds of time inside at least ``at_least`` recovered traversals at once."""
    marks = sorted([(e.entry_ns, 1) for e in events] + [(e.exit_ns, -1) for e in events])
    total, depth, last = 0, 0, 0
    for t, step in marks:
        if depth >= at_least:
            total += t - last
        depth += step
        last = t
    return total


def _distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Metres from point p to the segment a-b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    span = dx * dx + dy * dy
    s = 0.0 if span == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / span))
    return math.hypot(p[0] - a[0] - s * dx, p[1] - a[1] - s * dy)


def path_gap(
    path: Sequence[tuple[float, float]], times: Sequence[int], events: Sequence[Recovered]
) -> list[list[tuple[int, float]]]:
    """Per run of consecutive path points inside a recovered traversal: (time ns, metres from
    the point to the arc of the traversal in progress, the best supported where several are).
    Points outside every traversal break the runs."""
    ranked = sorted(
        (e for e in events if e.start is not None and e.end is not None),
        key=lambda e: (-e.support_share, e.entry_ns, e.event),
    )
    runs: list[list[tuple[int, float]]] = []
    current: list[tuple[int, float]] = []
    for p, t in zip(path, times, strict=True):
        e = next((e for e in ranked if e.entry_ns <= t <= e.exit_ns), None)
        if e is None or e.start is None or e.end is None:
            if current:
                runs.append(current)
            current = []
            continue
        current.append((t, _distance(p, e.start, e.end)))
    if current:
        runs.append(current)
    return runs


def _clock(t_ns: int, tz: str) -> str:
    return local_iso(t_ns, tz)[11:21]


def _recovered_parts(view: TraceView, tz: str) -> Markup:
    """The recovered traversals over time, the belief's distance from them, and their table."""
    events = view.recovered
    if not events:
        return heading("Recovered traversals") + para(
            "No traversal was recovered from this trace (make process writes them)."
        )
    t0 = min(view.start_ns, *(e.entry_ns for e in events))
    t1 = max([e.exit_ns for e in events] + list(view.believed_ns[-1:]))
    span_s = max((t1 - t0) / 1e9, 1.0)
    overlap_s = covered_ns(events, 2) / 1e9
    inside_s = covered_ns(events, 1) / 1e9
    out = heading("Recovered traversals") + para(
        f"{len(events)} traversals recovered from the belief (the events table: what training "
        f"learns from). {overlap_s:.1f} s of the trace lie inside two or more of them at once "
        f"(a consistent path has none); {inside_s / span_s:.0%} of the {span_s:.0f} s from the "
        "start to the last traversal lie inside one."
    )
    x = svg.axis([0.0, span_s / 60.0], "minutes since the start")
    bars = [
        svg_spans.Bar(
            lane,
            (e.entry_ns - t0) / 6e10,
            (e.exit_ns - t0) / 6e10,
            str(e.arc),
            _LANE_COLOURS[i % len(_LANE_COLOURS)],
            f"event {e.event}: arc {e.arc} ({e.u}-{e.v}) {_clock(e.entry_ns, tz)}-"
            f"{_clock(e.exit_ns, tz)}, weight {e.weight:.2f}, support {e.support_share:.2f}",
        )
        for i, (e, lane) in enumerate(zip(events, lanes(events), strict=True))
    ]
    out += figure(
        svg_spans.timeline(
            bars, x, f"Recovered traversals of trace {view.trace}", lane_label="lane"
        ),
        "Each bar one recovered traversal from entry to exit, labelled with its arc. Lane 0 holds "
        "them while they follow one another; a traversal that starts before the one before it "
        "has ended is pushed to the next lane: every bar below lane 0 is time the recovery puts "
        "the robot on two arcs at once.",
    )
    gaps = [("believed pose", svg_map.BELIEVED, view.believed_path, view.believed_ns)]
    if view.true_path:
        gaps.insert(0, ("true pose", "#222", view.true_path, view.true_ns))
    series = [
        svg.Series(name, tuple(((t - t0) / 6e10, d) for t, d in run), colour)
        for name, colour, path, times in gaps
        if len(path) == len(times)
        for run in path_gap(path, times, events)
    ]
    if series:
        ys = [d for s in series for _, d in s.points]
        out += figure(
            svg.line_chart(
                series,
                x,
                svg.axis(ys, "metres from the arc", [0.0]),
                "Distance from the recovered traversal's arc",
                legend=[(name, colour) for name, colour, _, _ in gaps],
                width=900,
                height=300,
            ),
            "At each pose inside a recovered traversal, its distance from the straight line "
            "between the arc's nodes (the best supported traversal where several overlap). Near 0 "
            "the recovery follows the belief; where the line climbs, the belief is elsewhere "
            "than the arc recovered for that time; gaps are time outside every traversal.",
        )
    rows = []
    previous_exit: int | None = None
    for e in events:
        overlap = None if previous_exit is None else max(0.0, (previous_exit - e.entry_ns) / 1e9)
        previous_exit = e.exit_ns if previous_exit is None else max(previous_exit, e.exit_ns)
        rows.append(
            [
                e.event,
                e.arc,
                e.u,
                e.v,
                _clock(e.entry_ns, tz),
                _clock(e.exit_ns, tz),
                round((e.exit_ns - e.entry_ns) / 1e9, 2),
                e.weight,
                e.support_share,
                overlap,
            ]
        )
    out += table(
        [
            "event",
            "arc",
            "from",
            "to",
            "entry, local",
            "exit, local",
            "seconds",
            "weight",
            "support share",
            "overlap with earlier, s",
        ],
        rows,
        scroll=True,
    )
    return out


def trace_page(view: TraceView, tz: str, health: dict[str, Any] | None = None) -> str:
    """One trace on its map: its belief at a few steps, its true path (where the trace has the
    truth channel) and the traversals recovered from it; ``health``: the trace's row of
    sql/report_health.sql, where the dataset has one."""
    clouds = [
        svg_map.Cloud(
            f"belief at step {k} ({local_iso(t_ns, tz)[11:19]})",
            _CLOUD_COLOURS[i % len(_CLOUD_COLOURS)],
            poses,
        )
        for i, (k, t_ns, poses) in enumerate(view.clouds)
    ]
    recovered = [
        svg_map.Traversal(
            *e.start,
            *e.end,
            f"event {e.event}: arc {e.arc} ({e.u}-{e.v}) {_clock(e.entry_ns, tz)}-"
            f"{_clock(e.exit_ns, tz)}, weight {e.weight:.2f}",
        )
        for e in view.recovered
        if e.start is not None and e.end is not None
    ]
    fig = svg_map.trace_svg(
        view.segments,
        view.nodes,
        f"trace {view.trace}",
        true_path=view.true_path,
        believed_path=view.believed_path,
        clouds=clouds,
        recovered=recovered,
    )
    facts = [
        ("trace", view.trace),
        ("file", view.file),
        ("site time zone", tz),
        ("start, local", local_iso(view.start_ns, tz)),
        ("start, UTC", local_iso(view.start_ns, "UTC")),
        ("steps" if view.kind == "trace" else "AMCL updates", view.steps),
        ("recovered traversals", len(view.recovered)),
    ]
    if health is not None:
        share = health.get("explained_share")
        facts += [
            ("recovery", "plausible" if health.get("plausible") else health.get("warning")),
            ("seconds on two arcs at once", health.get("overlap_s")),
            ("traversals faster than possible", health.get("n_too_fast")),
            ("moving time inside a traversal", None if share is None else f"{share:.0%}"),
        ]
    if view.kind == "trace":
        caption = (
            "The map as the trace's foxglove.SceneUpdate draws it; the true path "
            "(foxglove.PoseInFrame), the believed path (foxglove.FrameTransforms map to "
            "base_link), the most likely poses of the belief (foxglove.PosesInFrame, the "
            "largest dot the most likely) at a few steps, and the recovered traversals along "
            "their arcs (hover for times)."
        )
        note = para("Open the trace in Foxglove for the same messages over time (3D panel).")
    else:
        caption = (
            "The site's map; the believed path (/amcl_pose), the most likely particles of the "
            "cloud (/particle_cloud, the largest dot the most likely) at a few updates, and the "
            "recovered traversals along their arcs (hover for times). A bag has no true path."
        )
        note = Markup("")
    body = table(["", "value"], facts) + figure(fig, caption) + _recovered_parts(view, tz) + note
    return page(f"Trace {view.trace}", body)


def traces_page(views: list[TraceView]) -> str:
    """The list of trace viewer pages."""
    body = para(
        f"A static viewer for the first {VIEWER_TRACES} robot traces whose raw file is at hand "
        "(by id; where the dataset has recovery health, the implausible ones first): the project's "
        "traces with Foxglove's well-known channels (the map, the true path "
        "and the belief at a few steps, the messages Foxglove shows) and ROS 2 bags (the site's "
        "map, AMCL's pose and particle clouds), each with the traversals recovered from it."
    )
    if views:
        body += bullets(
            join(
                (
                    link(page_name(v.trace), v.trace),
                    f": {v.steps} {'steps' if v.kind == 'trace' else 'AMCL updates'}, "
                    f"{len(v.recovered)} recovered traversals",
                )
            )
            for v in views
        )
    else:
        body += para("No trace with Foxglove channels or bag with its raw file was found.")
    return page("Trace viewer", body)
