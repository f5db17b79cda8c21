"""Trace viewer pages: the list of traces shown, and one trace on its map."""

from __future__ import annotations

from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.render import bullets, figure, join, link, page, para, table
from pipeline.interfaces.report.viewer import CLOUD_COLOURS, VIEWER_TRACES, TraceView
from pipeline.model.clock import local_iso


def page_name(trace: str) -> str:
    return f"trace-{trace}.html"


def trace_page(view: TraceView, tz: str) -> str:
    """One trace on its map, with its belief at a few steps."""
    clouds = [
        svg_map.Cloud(
            f"belief at step {k} ({local_iso(t_ns, tz)[11:19]})",
            CLOUD_COLOURS[i % len(CLOUD_COLOURS)],
            poses,
        )
        for i, (k, t_ns, poses) in enumerate(view.clouds)
    ]
    fig = svg_map.trace_svg(
        view.segments,
        view.nodes,
        f"trace {view.trace}",
        true_path=view.true_path,
        believed_path=view.believed_path,
        clouds=clouds,
    )
    facts = [
        ("trace", view.trace),
        ("file", view.file),
        ("site time zone", tz),
        ("start, local", local_iso(view.start_ns, tz)),
        ("start, UTC", local_iso(view.start_ns, "UTC")),
        ("steps", view.steps),
    ]
    body = (
        table(["", "value"], facts)
        + figure(
            fig,
            "The map as the trace's foxglove.SceneUpdate draws it; the true path "
            "(foxglove.PoseInFrame), the believed path (foxglove.FrameTransforms map to "
            "base_link) and the most likely poses of the belief (foxglove.PosesInFrame, the "
            "largest dot the most likely) at a few steps.",
        )
        + para("Open the trace in Foxglove for the same messages over time (3D panel).")
    )
    return page(f"Trace {view.trace}", body)


def traces_page(views: list[TraceView]) -> str:
    """The list of trace viewer pages."""
    body = para(
        f"A static viewer for the first {VIEWER_TRACES} robot traces (by id) whose raw file is "
        "at hand and carries Foxglove's well-known channels: the map, the true path and the "
        "belief at a few steps, drawn from the same messages Foxglove shows."
    )
    if views:
        body += bullets(
            join((link(page_name(v.trace), v.trace), f": {v.steps} steps")) for v in views
        )
    else:
        body += para("No trace with Foxglove channels and its raw file was found.")
    return page("Trace viewer", body)
