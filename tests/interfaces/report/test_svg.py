"""The SVG figure functions: cost classes, axes, the map (y up, classes, escaping), the tree."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import polars as pl

from pipeline.interfaces.report import svg
from pipeline.model.costs import FEATURES
from pipeline.stages.train import fit_arc_tree, tree_doc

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


def map_of(weights: dict[int, float | None], **kw: object) -> str:
    nodes = {"a": (0.0, 0.0), "b": (10.0, 0.0), "c": (10.0, 5.0)}
    arcs = [svg.MapArc(1, "a", "b", weights[1], "arc-1.html"), svg.MapArc(2, "b", "c", weights[2])]
    return svg.map_svg(nodes, arcs, "test map", **kw)  # type: ignore[arg-type]


def test_map_draws_each_arc_by_class_with_y_up() -> None:
    root = parse(map_of({1: 3.0, 2: None}, routes=[svg.Route("r", (1, 2), "#00ff00")]))
    lines = root.findall(f".//{NS}line")
    assert len(lines) == 2
    much, no_tree = lines
    assert much.get("stroke") == svg.COST_CLASSES[3][3] and float(much.get("stroke-width", 0)) == 8
    assert no_tree.get("stroke-dasharray")  # not in the lookup: dashed, default colour
    # arc 2 goes from y=0 (b) up to y=5 (c): in SVG coordinates y decreases
    assert float(no_tree.get("y2", 0)) < float(no_tree.get("y1", 0))
    assert root.find(f".//{NS}a") is not None  # arcs with a page link to it
    route = root.find(f".//{NS}polyline")
    assert route is not None and len(route.get("points", "").split()) == 3  # a -> b -> c
    legend = " ".join(t.text or "" for t in root.iter(f"{NS}text"))
    for name, *_ in svg.COST_CLASSES:
        assert name in legend
    assert svg.NO_TREE[0] in legend
    # a map whose arcs all have a weight does not name the default's style
    learned = parse(map_of({1: 3.0, 2: 1.0}))
    assert svg.NO_TREE[0] not in " ".join(t.text or "" for t in learned.iter(f"{NS}text"))


def test_labels_are_escaped_and_output_is_deterministic() -> None:
    nodes = {"<script>x</script>": (0.0, 0.0), "b": (4.0, 0.0)}
    arcs = [svg.MapArc(1, "<script>x</script>", "b", 1.0)]
    out = svg.map_svg(nodes, arcs, "t & <b>", label_nodes=["<script>x</script>"])
    assert "<script>" not in out and "&lt;script&gt;x&lt;/script&gt;" in out
    parse(out)
    assert out == svg.map_svg(nodes, arcs, "t & <b>", label_nodes=["<script>x</script>"])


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


def test_tree_of_a_real_fit_shows_its_splits_and_leaves() -> None:
    rng = np.random.default_rng(0)
    n = 200
    ct = rng.integers(8 * 3600, 17 * 3600, n)
    lunch = (ct >= 41400) & (ct < 48600)
    y = np.where(lunch, 4.0, 1.0) * rng.lognormal(0, 0.05, n)
    X = pl.DataFrame(
        {
            "ct_s": ct,
            "day_of_week": rng.integers(1, 6, n),
            "speed_cm_s": 35.0,
            "prior_arc": -1,
            "goal": rng.choice(["O1", "<O2>"], n),
            "year": 2024,
            "month": 3,
            "date": 6,
        }
    ).select(FEATURES)
    fitted = fit_arc_tree(X, y, np.ones(n), seed=0, folds=5)
    doc = tree_doc(12, fitted, 0, 5)
    out = svg.tree_svg(doc, "arc 12")
    parse(out)
    leaves = doc["chosen"]["leaves"]
    assert leaves >= 3
    assert len(re.findall(r">leaf \d+<", out)) == leaves
    assert "ct_s &lt;= " in out and "(13:30)" in out  # the end of lunch, as clock time
    assert "<O2>" not in out


def test_trace_svg_is_y_up_escaped_and_deterministic() -> None:
    evil = "<script>alert(1)</script>"
    segs = [svg.Segment(0, 0, 10, 0, "#8a96a3", 3.0, f"arc-1 {evil}")]
    cloud = svg.Cloud(f"belief {evil}", "#2ca02c", ((0.0, 0.0, 0.0), (10.0, 5.0, np.pi / 2)))

    def draw() -> str:
        return svg.trace_svg(
            segs,
            [(0.0, 0.0, evil), (10.0, 5.0, "B")],
            f"trace {evil}",
            true_path=[(0.0, 0.0), (10.0, 5.0)],
            believed_path=[(0.0, 0.0), (10.0, 0.0)],
            clouds=[cloud],
        )

    s = draw()
    assert s == draw()
    assert "<script" not in s and "&lt;script&gt;" in s
    root = parse(s)
    dots = [c for c in root.iter(f"{NS}circle") if c.get("fill") == "#2ca02c"]
    assert len(dots) == 2 and float(dots[0].get("r", 0)) > float(dots[1].get("r", 0))
    # y up: the pose at y = 5 m is drawn above (smaller y) the one at y = 0
    assert float(dots[1].get("cy", 0)) < float(dots[0].get("cy", 0))


def test_map_of_an_imported_site_draws_every_arc_at_its_angle() -> None:
    from pipeline.model.world import load_world

    world = load_world("depot")  # float coordinates, arcs at any angle
    nodes = {n.id: (float(n.x), float(n.y)) for n in world.nodes.values()}
    arcs = [svg.MapArc(a.id, a.u, a.v, None) for a in world.arcs.values()]
    lines = parse(svg.map_svg(nodes, arcs, "depot")).findall(f".//{NS}line")
    assert len(lines) == len(world.arcs)
    for line, aid in zip(lines, sorted(world.arcs), strict=True):  # drawn in id order
        a = world.arcs[aid]
        (x1, y1), (x2, y2) = nodes[a.u], nodes[a.v]
        got = [float(line.get(k, "nan")) for k in ("x1", "y1", "x2", "y2")]
        # the same direction on the page, y flipped (y up)
        want = np.arctan2(-(y2 - y1), x2 - x1)
        assert abs(np.arctan2(got[3] - got[1], got[2] - got[0]) - want) < 0.02
