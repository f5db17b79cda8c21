"""SVG figures: charts, axes and cost classes."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pipeline.interfaces.report import svg

NS = "{http://www.w3.org/2000/svg}"


def parse(s: str) -> ET.Element:
    """The SVG as XML (it must be well-formed)."""
    return ET.fromstring(s)


def test_cost_classes_follow_the_paper_boundaries() -> None:
    assert [svg.cost_class(w) for w in (0.8, 1.0, 1.249, 1.25, 1.74, 1.75, 2.49, 2.5, 9.0)] == [
        0,
        0,
        0,
        1,
        1,
        2,
        2,
        3,
        3,
    ]
    widths = [c[4] for c in svg.COST_CLASSES]
    assert widths == sorted(widths) and len(set(widths)) == 4  # more expensive, thicker


def test_nice_ticks_cover_the_range_with_round_steps() -> None:
    assert svg.nice_ticks(1.0, 2.95) == [1.0, 1.5, 2.0, 2.5, 3.0]
    assert svg.nice_ticks(0.0, 1.0) == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    a = svg.axis([0.31, 4.2], "w")
    assert a.lo <= 0.31 and a.hi >= 4.2 and a.ticks[0][0] == a.lo


def test_line_chart_band_dots_and_marker() -> None:
    s = svg.Series(
        "m", ((1.0, 2.0), (4.0, 1.0)), "#123456", band=((1.0, 1.5, 2.5), (4.0, 0.5, 1.5))
    )
    out = svg.line_chart(
        [s],
        svg.axis([1, 4], "leaves"),
        svg.axis([0, 3], "mse"),
        "cv",
        dots=[svg.Dot(2.0, 1.0, "#ff0000", "<i>")],
        markers=[svg.Marker(4.0, "chosen")],
    )
    root = parse(out)
    assert root.find(f".//{NS}polygon") is not None and root.find(f".//{NS}polyline") is not None
    assert "&lt;i&gt;" in out and "chosen" in out


def test_histogram_has_one_bar_per_bin() -> None:
    out = svg.histogram([0.0, 0.5, 1.0, 1.5], [3, 10, 2], "h", "weight", marker=1.0)
    rects = [r for r in parse(out).iter(f"{NS}rect") if r.get("fill") == "#4c78a8"]
    assert len(rects) == 3
    heights = [float(r.get("height", 0)) for r in rects]
    assert heights[1] == max(heights)
