"""SVG estimates with intervals and spans in lanes: geometry, escaping, the same bytes."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from pipeline.interfaces.report import svg, svg_spans

NS = "{http://www.w3.org/2000/svg}"
EVIL = "<script>alert(1)</script>"


def test_intervals_share_an_axis_through_zero_and_escape_their_labels() -> None:
    series = [
        svg_spans.EstimateSeries(
            f"sim {EVIL}",
            "#1f5fd6",
            (svg_spans.Estimate(2.0, 1.0, 3.0), None, svg_spans.Estimate(-1.5)),
        ),
        svg_spans.EstimateSeries("model", "#15a34a", (svg_spans.Estimate(4.0, 3.5, 4.5),) * 3),
    ]

    def draw() -> str:
        return svg_spans.interval_chart(["a", EVIL, "c"], series, "t", "seconds saved", unit=" s")

    out = draw()
    assert out == draw() and EVIL not in out and "&lt;script&gt;" in out
    root = ET.fromstring(out)
    dots = root.findall(f".//{NS}circle")
    assert len(dots) == 5  # one per estimate given
    titles = [d.find(f"{NS}title").text for d in dots]  # type: ignore[union-attr]
    assert titles == [  # row by row, the series in order within a row
        f"sim {EVIL}, a: 2.00 s [1.00, 3.00]",
        "model, a: 4.00 s [3.50, 4.50]",
        f"model, {EVIL}: 4.00 s [3.50, 4.50]",
        f"sim {EVIL}, c: -1.50 s",  # no interval: the point alone
        "model, c: 4.00 s [3.50, 4.50]",
    ]
    x = {float(d.get("cx", "nan")) for d in dots}
    zero = [ln for ln in root.findall(f".//{NS}line") if ln.get("stroke-dasharray") == "4 3"]
    assert len(zero) == 1 and min(x) < float(zero[0].get("x1", "nan")) < max(x)
    whiskers = [ln for ln in root.findall(f".//{NS}line") if ln.get("stroke-width") == "1.6"]
    assert len(whiskers) == 3 * 4  # the line and its two caps, for each of the four intervals


def test_timeline_bars_keep_their_lanes_and_times() -> None:
    bars = [
        svg_spans.Bar(0, 0.0, 2.0, "12", "#d62728", f"event 0 {EVIL}"),
        svg_spans.Bar(1, 1.0, 1.5, "13", "#9467bd", "event 1"),
        svg_spans.Bar(0, 2.0, 4.0, "14", "#d62728", "event 2"),
    ]
    out = svg_spans.timeline(bars, svg.axis([0.0, 4.0], "minutes"), "spans")
    assert EVIL not in out
    rects = [
        r for r in ET.fromstring(out).findall(f".//{NS}rect") if r.find(f"{NS}title") is not None
    ]
    assert len(rects) == 3
    ys = [float(r.get("y", "nan")) for r in rects]
    assert ys[0] == ys[2] < ys[1]  # lane 0 above lane 1
    xs = [(float(r.get("x", "nan")), float(r.get("width", "nan"))) for r in rects]
    assert xs[0][0] + xs[0][1] == xs[2][0]  # the second starts where the first ends
    assert re.findall(r">(1[24])</text>", out) == ["12", "14"]  # labels that fit their bars
