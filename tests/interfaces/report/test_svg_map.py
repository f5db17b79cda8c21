"""SVG maps: the map by cost class and a trace on its map."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from pipeline.interfaces.report import svg, svg_map

NS = "{http://www.w3.org/2000/svg}"


def parse(s: str) -> ET.Element:
    """The SVG as XML (it must be well-formed)."""
    return ET.fromstring(s)


def map_of(weights: dict[int, float | None], **kw: object) -> str:
    nodes = {"a": (0.0, 0.0), "b": (10.0, 0.0), "c": (10.0, 5.0)}
    arcs = [
        svg_map.MapArc(1, "a", "b", weights[1], "arc-1.html"),
        svg_map.MapArc(2, "b", "c", weights[2]),
    ]
    return svg_map.map_svg(nodes, arcs, "test map", **kw)  # type: ignore[arg-type]


def test_map_draws_each_arc_by_class_with_y_up() -> None:
    root = parse(map_of({1: 3.0, 2: None}, routes=[svg_map.Route("r", (1, 2), "#00ff00")]))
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
    arcs = [svg_map.MapArc(1, "<script>x</script>", "b", 1.0)]
    out = svg_map.map_svg(nodes, arcs, "t & <b>", label_nodes=["<script>x</script>"])
    assert "<script>" not in out and "&lt;script&gt;x&lt;/script&gt;" in out
    parse(out)
    assert out == svg_map.map_svg(nodes, arcs, "t & <b>", label_nodes=["<script>x</script>"])


def test_trace_svg_is_y_up_escaped_and_deterministic() -> None:
    evil = "<script>alert(1)</script>"
    segs = [svg_map.Segment(0, 0, 10, 0, "#8a96a3", 3.0, f"arc-1 {evil}")]
    cloud = svg_map.Cloud(f"belief {evil}", "#2ca02c", ((0.0, 0.0, 0.0), (10.0, 5.0, np.pi / 2)))

    def draw() -> str:
        return svg_map.trace_svg(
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
    arcs = [svg_map.MapArc(a.id, a.u, a.v, None) for a in world.arcs.values()]
    lines = parse(svg_map.map_svg(nodes, arcs, "depot")).findall(f".//{NS}line")
    assert len(lines) == len(world.arcs)
    for line, aid in zip(lines, sorted(world.arcs), strict=True):  # drawn in id order
        a = world.arcs[aid]
        (x1, y1), (x2, y2) = nodes[a.u], nodes[a.v]
        got = [float(line.get(k, "nan")) for k in ("x1", "y1", "x2", "y2")]
        # the same direction on the page, y flipped (y up)
        want = np.arctan2(-(y2 - y1), x2 - x1)
        assert abs(np.arctan2(got[3] - got[1], got[2] - got[0]) - want) < 0.02
