"""Worlds imported from a site's files: nav2_route graphs and map-server maps, real and broken."""

from __future__ import annotations

import itertools
import math
import os
import re
import subprocess
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest

from pipeline.core import paths
from pipeline.core.errors import SiteFileError, WorldSpecError
from pipeline.model.datasets import RunSpec
from pipeline.model.planner import Planner
from pipeline.model.pomdp import compile_world, obs_code
from pipeline.model.site import (
    RouteGraph,
    import_site,
    parse_graph,
    read_graph,
    read_map,
    read_pgm,
    site_world,
)
from pipeline.model.world import World, parse_world
from pipeline.stages.simulate import simulate_run
from tests.site_graphs import SHAPES

NAV2 = paths.SHARED_DATA / "nav2"
SITES = [
    ("depot_graph.geojson", "depot.yaml"),
    ("turtlebot3_graph.geojson", "tb3_sandbox.yaml"),
    ("sample_graph.geojson", None),
]


def shared(name: str) -> Path:
    p = NAV2 / name
    if not p.exists():
        pytest.skip(f"{p} not available")
    return p


def node(i: int, x: float, y: float) -> dict[str, Any]:
    return {
        "type": "Feature",
        "properties": {"id": i},
        "geometry": {"type": "Point", "coordinates": [x, y]},
    }


def edge(i: int, s: int, e: int, **props: Any) -> dict[str, Any]:
    return {
        "type": "Feature",
        "properties": {"id": i, "startid": s, "endid": e, **props},
        "geometry": {"type": "LineString", "coordinates": [[0.0, 0.0], [1.0, 0.0]]},
    }


def collection(*features: dict[str, Any]) -> bytes:
    return orjson.dumps({"type": "FeatureCollection", "features": list(features)})


# a T of two-way edges at odd angles, one one-way edge, and two edges from 1 to 2
SMALL = collection(
    node(1, 0.0, 0.0),
    node(2, 3.3, 1.2),
    node(3, -0.3, 0.3),
    node(4, 0.5, -6.0),
    edge(10, 1, 2),
    edge(11, 2, 1),
    edge(12, 1, 3),
    edge(13, 3, 1),
    edge(14, 4, 1),  # one-way, into node 1
)


def one_way_site() -> World:
    """A triangle: 1 -> 2 one-way (edge 7, the short side), 2 - 3 and 3 - 1 two-way."""
    pts = ((1, [0.0, 0.0]), (2, [5.0, 0.0]), (3, [2.5, 3.0]))
    feats = [
        {
            "type": "Feature",
            "properties": {"id": i},
            "geometry": {"type": "Point", "coordinates": c},
        }
        for i, c in pts
    ]
    feats += [
        {
            "type": "Feature",
            "properties": {"id": i, "startid": s, "endid": e},
            "geometry": {"type": "LineString", "coordinates": []},
        }
        for i, s, e in ((7, 1, 2), (8, 2, 3), (9, 3, 2), (10, 3, 1), (11, 1, 3))
    ]
    text = orjson.dumps({"type": "FeatureCollection", "features": feats})
    return site_world(parse_graph(text, "triangle.geojson"), name="triangle").world


@pytest.mark.parametrize(("graph", "site_map"), SITES, ids=[g for g, _ in SITES])
def test_shared_graphs_import_with_their_ids_and_compile(graph: str, site_map: str | None) -> None:
    got = import_site(shared(graph), shared(site_map) if site_map else None)
    raw = orjson.loads(shared(graph).read_bytes())["features"]
    points = {f["properties"]["id"]: f for f in raw if f["geometry"]["type"] == "Point"}
    lines = [f["properties"] for f in raw if f["geometry"]["type"] != "Point"]
    w = got.world
    # every node id is kept: as a node, or as an alias of the node at its place
    kept = {n.nav2_id for n in w.nodes.values()} | {a for n in w.nodes.values() for a in n.aliases}
    assert kept == set(points)
    for n in w.nodes.values():
        assert n.id == str(n.nav2_id)
        assert [n.x, n.y] == points[n.nav2_id]["geometry"]["coordinates"][:2]
    name_of = {n.nav2_id: n.id for n in w.nodes.values()}
    name_of |= {a: n.id for n in w.nodes.values() for a in n.aliases}
    # every edge id is on the arc joining its nodes, in its direction
    where: dict[int, tuple[str, str]] = {}
    for a in w.arcs.values():
        assert a.id == min(a.forward + a.reverse) and a.length > 0
        where |= {e: (a.u, a.v) for e in a.forward} | {e: (a.v, a.u) for e in a.reverse}
    assert len(where) == sum(len(a.forward) + len(a.reverse) for a in w.arcs.values())
    assert set(where) == {p["id"] for p in lines}
    for p in lines:
        assert where[p["id"]] == (name_of[p["startid"]], name_of[p["endid"]])
    assert not any(a.oneway for a in w.arcs.values())  # all three graphs are two-way
    model = compile_world(w)
    for t in model.trans:
        np.testing.assert_allclose(np.asarray(t.sum(axis=1)).ravel(), 1.0)
    np.testing.assert_allclose(model.obs_lik.sum(axis=1), 1.0)
    for name, c in model.node_cell.items():  # a heading along every arc that meets there
        assert model.n_headings(c) >= len(w.arcs_of(name))
        assert {int(a) for a in model.nbr_arc[c] if a >= 0} == {a.id for a in w.arcs_of(name)}


def test_depot_quirks_are_merged_and_reported() -> None:
    got = import_site(shared("depot_graph.geojson"), shared("depot.yaml"))
    assert got.world.nodes["6"].aliases == (33,) and "33" not in got.world.nodes
    assert len(got.world.nodes) == 33 and len(got.world.arcs) == 36
    listed_twice = [w for w in got.warnings if "listed again" in w]
    assert len(listed_twice) == 6 and all("depot_graph.geojson: feature" in w for w in listed_twice)
    # the depot's edges run through free space on its map: no map warning
    assert not [w for w in got.warnings if "depot.pgm" in w]
    assert got.world.site is not None and got.world.site.map_size == (604, 307)
    lengths = sorted(a.length for a in got.world.arcs.values())
    assert 1.3 < lengths[0] < 1.5 and 8.5 < lengths[-1] < 9.0


def test_turtlebot3_parallel_edges_share_one_arc() -> None:
    w = import_site(shared("turtlebot3_graph.geojson")).world
    (arc,) = [a for a in w.arcs.values() if 50 in a.forward + a.reverse]
    assert (arc.u, arc.v) == ("1", "4") and arc.reverse == (36, 50)


def test_sample_graph_metadata_gives_type_and_corridor() -> None:
    w = import_site(shared("sample_graph.geojson")).world
    assert w.arcs[9].type == "door"  # its edge has an open_door operation
    assert w.arcs[9].corridor == "aisle 14"  # metadata.aisle_number
    assert w.arcs[11].type == "corridor" and w.arcs[11].corridor == "c9"  # straight on from 9


def test_committed_depot_world_is_what_the_importer_makes() -> None:
    got = import_site(
        shared("depot_graph.geojson"),
        shared("depot.yaml"),
        extra_path=paths.REPO / "datasets" / "sites" / "depot.yaml",
    )
    assert (paths.WORLDS / "depot.yaml").read_text() == got.text
    w = got.world
    assert w.timezone == "Europe/Madrid"
    rules = {r.name: r for r in w.schedule}
    assert rules["monday deliveries"].days == (0,)  # a day-of-week rule
    assert rules["forklift loading"].start_s == 10 * 3600  # a time-of-day rule
    assert {a.corridor for a in w.arcs.values()} == {
        "docks",
        "main aisle",
        "ramps",
        "south aisle",
        "east aisle",
        "picking",
    }


def test_one_way_edges_stay_one_way_and_ids_are_kept() -> None:
    w = site_world(parse_graph(SMALL, "small.geojson")).world
    assert w.arcs[10].forward == (10,) and w.arcs[10].reverse == (11,)
    assert w.arcs[14].oneway and (w.arcs[14].u, w.arcs[14].v) == ("4", "1")
    assert w.arcs[14].forward == (14,) and w.arcs[14].reverse == ()
    assert w.arcs[10].length == pytest.approx(math.hypot(3.3, 1.2))
    assert w.nodes["4"].kind == "end" and w.nodes["1"].kind == "junction"


def test_import_is_deterministic() -> None:
    a = site_world(parse_graph(SMALL, "small.geojson"), name="s", timezone="Europe/Madrid")
    b = site_world(parse_graph(SMALL, "small.geojson"), name="s", timezone="Europe/Madrid")
    assert a.text == b.text and a.world.hash == b.world.hash and a.world.timezone == "Europe/Madrid"


BAD = [
    (b'{"type": "Feature"}', "not a GeoJSON FeatureCollection"),
    (b"[1, 2", "not valid JSON"),
    (collection(node(1, 0, 0), edge(5, 1, 2)), "feature 1 (edge id 5): endid 2 is not a node"),
    (
        collection(
            {
                "type": "Feature",
                "properties": {"name": "x"},
                "geometry": {"type": "Point", "coordinates": [0, 0]},
            }
        ),
        "feature 0 (node id None): no id",
    ),
    (
        collection(
            node(1, 0, 0), node(2, 1, 0), {**edge(5, 1, 2), "properties": {"id": 5, "endid": 2}}
        ),
        "feature 2 (edge id 5): no startid",
    ),
    (
        collection(node(1, 0, 0), node(1, 1, 0), edge(5, 1, 2)),
        "feature 1 (node id 1): node id 1 also at feature 0",
    ),
    (
        collection(node(1, 0, 0), node(2, 1, 0), node(3, 0, 1), edge(5, 1, 2), edge(5, 1, 3)),
        "feature 4 (edge id 5): edge id 5 also names another edge (feature 3)",
    ),
    (
        collection(node(1, 0, 0), node(2, 1, 0), edge(2, 1, 2)),
        "feature 2 (edge id 2): id 2 is also a node's",
    ),
    (
        collection(node(1, 0, 0), node(2, 1, 0), edge(-3, 1, 2)),
        "id -3 is not an unsigned 32-bit integer",
    ),
    (collection(node(1, 0, 0)), "the graph has no edges"),
    (collection(node(2**32, 0, 0), node(2, 1, 0), edge(5, 2, 2**32)), "not an unsigned 32-bit"),
]


@pytest.mark.parametrize(("text", "fault"), BAD, ids=[f for _, f in BAD])
def test_bad_graphs_get_one_line_errors_naming_file_and_feature(
    tmp_path: Path, text: bytes, fault: str
) -> None:
    path = tmp_path / "bad.geojson"
    path.write_bytes(text)
    with pytest.raises(SiteFileError) as err:
        site_world(read_graph(path))
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and fault in msg and "\n" not in msg


def test_pgm_and_map_yaml_are_read_as_map_server_does(tmp_path: Path) -> None:
    # 4 x 2 image, top row first: white (free), black (occupied), grey (unknown), white
    pix = bytes([254, 0, 205, 254, 254, 254, 0, 254])
    (tmp_path / "m.pgm").write_bytes(b"P5\n# a comment\n4 2\n255\n" + pix)
    (tmp_path / "a.pgm").write_text("P2\n4 2\n255\n254 0 205 254\n254 254 0 254\n")
    np.testing.assert_array_equal(read_pgm(tmp_path / "m.pgm"), read_pgm(tmp_path / "a.pgm"))
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.5\norigin: [-1.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    m = read_map(tmp_path / "m.yaml")
    np.testing.assert_array_equal(m.occ, [[0, 1, -1, 0], [0, 0, 1, 0]])
    assert m.size == (4, 2)
    assert m.at(-0.75, 0.75) == 0 and m.at(-0.25, 0.75) == 1 and m.at(0.25, 0.25) == 1
    assert m.at(5.0, 0.0) == -1  # off the map
    (tmp_path / "n.yaml").write_text(
        "image: m.pgm\nresolution: 0.5\norigin: [-1, 0, 0]\nnegate: 1\n"
    )
    assert read_map(tmp_path / "n.yaml").occ[0, 1] == 0  # negated: black is free
    # an edge through the wall at x in [0, 0.5) is reported, the graph still imports
    g = collection(node(1, -0.9, 0.2), node(2, 0.9, 0.2), edge(5, 1, 2), edge(6, 2, 1))
    got = site_world(parse_graph(g, "g.geojson"), m)
    assert any("edge 5 (1-2) crosses" in w and "m.pgm" in w for w in got.warnings)


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ("image: m.pgm\norigin: [0, 0, 0]\n", "no resolution"),
        ("image: m.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nmode: raw\n", "mode 'raw'"),
        ("image: gone.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n", "gone.pgm: cannot read"),
    ],
)
def test_bad_maps_get_one_line_errors(tmp_path: Path, text: str, fault: str) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5 1 1 255 \x00")
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(SiteFileError) as err:
        read_map(tmp_path / "m.yaml")
    assert fault in str(err.value) and "\n" not in str(err.value)


def test_extra_names_corridors_by_either_edge_and_rejects_unknown_keys() -> None:
    g: RouteGraph = parse_graph(SMALL, "small.geojson")
    w = site_world(g, extra={"corridors": {"spur": [13], "entry": [14]}}).world
    assert w.arcs[12].corridor == "spur" and w.arcs[14].corridor == "entry"
    with pytest.raises(SiteFileError, match=r"x\.yaml: unknown keys"):
        site_world(g, extra={"colour": "red"}, extra_origin="x.yaml")
    with pytest.raises(SiteFileError, match="edge id 99"):
        site_world(g, extra={"corridors": {"a": [99]}}, extra_origin="x.yaml")


def test_the_map_gives_the_sonar_its_walls_and_openings(tmp_path: Path) -> None:
    # 12 x 6 m at 0.5 m: free, a wall along y in [3.5, 4) with a 1.5 m gap at x in [4, 5.5)
    occ = np.zeros((12, 24), dtype=np.uint8) + 254
    wall_row = 12 - 1 - 7  # the image row of y in [3.5, 4)
    occ[wall_row, :] = 0
    occ[wall_row, 8:11] = 254
    (tmp_path / "m.pgm").write_bytes(b"P5 24 12 255\n" + occ.tobytes())
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [0, 0, 0]\n")
    g = collection(node(1, 1.0, 2.5), node(2, 9.0, 2.5), edge(5, 1, 2), edge(6, 2, 1))
    got = site_world(parse_graph(g, "g.geojson"), read_map(tmp_path / "m.yaml"))
    arc = got.world.arcs[5]
    # interior cells at x = 2..8; north (left, facing east) is the wall but for the gap at x = 4, 5
    assert arc.left == "wwoowww" and arc.right == "ooooooo"
    model = compile_world(got.world)
    for i, c in enumerate(np.flatnonzero(model.cell_arc == 5)):
        east = model.state(int(c), int(np.argmin(np.abs(model.heading_deg[c, :4]))))
        want = obs_code(1 if arc.left[i] == "o" else 0, 1, 1)
        assert model.true_obs[east] == want


def test_odd_but_harmless_input_imports_with_warnings() -> None:
    two_pieces = collection(
        node(1, 0, 0),
        node(2, 2, 0),
        node(3, 4, 0),
        node(7, 0, 9),
        node(8, 3, 9),
        edge(10, 1, 2, operations=5),  # not an object: nothing to read, nothing to fail on
        edge(11, 2, 1),
        edge(12, 2, 3),
        edge(13, 3, 2),
        edge(14, 7, 8),
    )
    got = site_world(parse_graph(two_pieces, "g.geojson"))
    assert any("in pieces" in w for w in got.warnings)
    assert got.world.tasks.stops == ("1", "3")  # the ends of the larger piece


def test_an_extra_files_fault_names_it() -> None:
    bad = {"schedule": [{"name": "x", "area": {"corridor": "nowhere"}, "slowdown": 2.0}]}
    with pytest.raises(SiteFileError) as err:
        site_world(parse_graph(SMALL, "small.geojson"), extra=bad, extra_origin="extra.yaml")
    msg = str(err.value)
    assert "small.geojson with extra.yaml" in msg and "no arc is in corridor 'nowhere'" in msg


def test_an_edited_site_world_keeps_its_nav2_ids_unique() -> None:
    text = site_world(parse_graph(SMALL, "small.geojson"), name="s").text
    assert parse_world(text, "s.yaml").arcs[12].reverse == (13,)
    for bad, fault in (
        (text.replace("reverse: [13]", "reverse: [11]"), "nav2 id 11 of arc 12 is also arc 10's"),
        (text.replace("nav2: 3", "nav2: 2"), "nav2 id 2 of node 3 is also node 2's"),
    ):
        with pytest.raises(WorldSpecError, match=re.escape(fault)):
            parse_world(bad, "s.yaml")


# --- every shape nav2_route loads ------------------------------------------------------------


def shape_import(name: str) -> Any:
    return site_world(parse_graph(orjson.dumps(SHAPES[name]()), f"{name}.geojson"), name=name)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_each_shape_imports_to_a_world_the_simulator_drives(name: str, tmp_path: Path) -> None:
    got = shape_import(name)
    w = got.world
    model = compile_world(w)
    for t in model.trans:
        np.testing.assert_allclose(np.asarray(t.sum(axis=1)).ravel(), 1.0)
    np.testing.assert_allclose(model.obs_lik.sum(axis=1), 1.0)
    for node_name, c in model.node_cell.items():
        assert {int(a) for a in model.nbr_arc[c] if a >= 0} == {a.id for a in w.arcs_of(node_name)}
        n = w.nodes[node_name]
        assert model.pose_state(n.x, n.y, 0.0) in range(model.state(c, 0), model.state(c + 1, 0))
    # the spec as written parses to the same world, and the simulator drives a run on it
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(got.text)
    assert parse_world(got.text, str(spec)).hash == w.hash
    stops = tuple(w.tasks.stops[:3])
    sim = simulate_run(RunSpec("r", "t", str(spec), 7, datetime(2026, 3, 2, 9), stops=stops))
    assert sim.meta.extra["outcome"] == "all legs reached"
    # the planner routes between every two stops, one-way arcs only their way
    planner = Planner(w, None)
    for a, b in itertools.permutations(w.tasks.stops[:4], 2):
        plan = planner.plan(a, b, datetime(2026, 3, 2, 9))
        assert plan.nodes[0] == a and plan.nodes[-1] == b
        for u, arc in zip(plan.nodes, plan.arcs, strict=False):
            assert not w.arcs[arc].oneway or w.arcs[arc].u == u


def test_skip_edges_run_along_the_chain_of_arcs_between_their_nodes() -> None:
    got = shape_import("skip_edges")
    w = got.world
    assert set(w.chains) == {10004, 10005, 10020, 10021, 10022}
    c = w.chains[10004]
    assert c.path == ("2", "1", "13") and w.chains[10005].path == ("13", "1", "2")
    assert c.arcs == (10000, 10002)  # the arcs of 2-1 and 1-13, edges of their own
    assert 10004 in w.arcs[10000].forward and 10005 in w.arcs[10000].reverse
    # 82-84 is no edge of its own: an arc only the chains 80-84 and 84-80 run along
    (arc,) = [a for a in w.arcs.values() if {a.u, a.v} == {"82", "84"}]
    assert (arc.id, arc.u, arc.v, arc.forward, arc.reverse) == (
        10021,
        "82",
        "84",
        (10021,),
        (10022,),
    )
    # the one-way skip 76 -> 80 makes 78 -> 80 no one-way arc: 78-80 has edges both ways
    assert w.chains[10020].path == ("76", "78", "80")
    assert not any(a.oneway for a in w.arcs.values())
    # what changed is said, printed and in the spec
    assert len(got.changes) == 5 and all("passes through node" in ch for ch in got.changes)
    assert w.site is not None and w.site.changes == got.changes
    assert sum(f"changed: {ch}" in x for ch in got.changes for x in got.warnings) == 5
    assert "chains:\n  - {edge: 10004, path: ['2', '1', '13']}" in got.text


def test_warehouse_aisles_and_skips() -> None:
    got = shape_import("warehouse")
    w = got.world
    assert w.chains[3002].path == ("21", "31", "41", "51")
    assert w.chains[3004].path == ("2", "12", "22", "32", "42", "52")
    assert w.site is not None
    assert [(e.edge, e.start, e.end) for e in w.site.set_aside] == [(3005, 12, 12)]
    assert w.arcs[1010].oneway and w.arcs[1011].oneway  # odd aisles one-way north
    assert min(a.length for a in w.arcs.values()) == pytest.approx(0.6)
    assert max(a.length for a in w.arcs.values()) == pytest.approx(10.0)
    # parallel aisles 2 m apart stay apart: no two aisles share a cell
    model = compile_world(w)
    aisle_cells = model.cell_xy[model.cell_arc >= 0]
    assert len({(round(x, 6), round(y, 6)) for x, y in aisle_cells}) == len(aisle_cells)


def test_close_nodes_and_crossings() -> None:
    got = shape_import("close_nodes")
    assert got.world.nodes["3"].aliases == (4,) and "4" not in got.world.nodes
    assert got.changes == ("node 4 is 0.50 mm from node 3: merged into it (an arc under 1 mm"
                           " has no length to time)",)  # fmt: skip
    assert got.world.arcs[100].length == pytest.approx(0.3)
    assert any("shorter than the POMDP's 1 m cell" in x for x in got.warnings)
    crossing = shape_import("crossing")
    assert not crossing.changes
    assert any("1 crossings without a node" in x and "(3.00, 3.00)" in x for x in crossing.warnings)
    small = shape_import("small_angles")
    assert any("leave a node less than 10 degrees apart" in x for x in small.warnings)
    assert len(small.world.arcs) == 4


def test_the_aws_sample_shapes_self_loop_is_set_aside() -> None:
    got = shape_import("one_way_and_loop")
    w = got.world
    assert w.site is not None and [(e.edge, e.reason) for e in w.site.set_aside] == [
        (33, "a self-loop")
    ]
    assert [a.oneway for a in (w.arcs[30], w.arcs[31], w.arcs[32])] == [True, True, True]
    assert "set_aside:\n    - {edge: 33, from: 4, to: 4, reason: a self-loop}" in got.text


def test_an_edited_chain_that_disagrees_with_its_arcs_is_refused() -> None:
    text = shape_import("skip_edges").text
    bad = text.replace(
        "{edge: 10004, path: ['2', '1', '13']}", "{edge: 10004, path: ['2', '1', '76']}"
    )
    with pytest.raises(WorldSpecError, match="no arc between 1 and 76"):
        parse_world(bad, "s.yaml")
    bad = text.replace(
        "{edge: 10004, path: ['2', '1', '13']}", "{edge: 10006, path: ['2', '1', '13']}"
    )
    with pytest.raises(WorldSpecError, match="does not list it"):
        parse_world(bad, "s.yaml")


# --- hostile site files: one line, bounded memory --------------------------------------------

GIB = 1 << 30


def _limited_import(args: list[str]) -> subprocess.CompletedProcess[str]:
    """What `sitcost world import GRAPH [--map M] [--extra E]` does (import_site, compile_world),
    in a process that may not grow past 1 GiB of address space once the modules are loaded."""
    code = (
        "import resource, sys\n"
        "from pipeline.core.errors import SitcostError\n"
        "from pipeline.model.pomdp import compile_world\n"
        "from pipeline.model.site import import_site\n"
        f"resource.setrlimit(resource.RLIMIT_AS, ({GIB}, {GIB}))\n"
        "a = sys.argv[1:]\n"
        "opt = dict(zip(a[1::2], a[2::2]))\n"
        "try:\n"
        "    got = import_site(a[0], opt.get('--map'), extra_path=opt.get('--extra'))\n"
        "    compile_world(got.world)\n"
        "except SitcostError as exc:\n"
        "    sys.exit(f'sitcost: {exc}')\n"
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "POLARS_MAX_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )


def _hostile_cases(d: Path) -> list[tuple[list[str], str]]:
    def fc(nodes: list[tuple[int, list[float]]]) -> bytes:
        feats = [node(i, *xy) for i, xy in nodes] + [edge(9, 1, 2), edge(8, 2, 1)]
        return collection(*feats)

    (d / "far.geojson").write_bytes(fc([(1, [0.0, 0.0]), (2, [1e7, 0.0])]))
    (d / "huge.geojson").write_bytes(fc([(1, [1e308, -1e308]), (2, [0.0, 0.0])]))
    (d / "ok.geojson").write_bytes(fc([(1, [0.5, 0.5]), (2, [3.5, 0.5])]))
    (d / "big.yaml").write_text("limits: {max_extent_m: 1e12}\n")
    (d / "m.pgm").write_bytes(b"P5 100 100 255\n" + bytes([254]) * 10000)
    (d / "p2.pgm").write_text("P2\n2 2\n255\n254 254\n25x 254\n")
    (d / "large.pgm").write_bytes(b"P2 2000 2000 255\n" + b"254 " * 4_000_000)
    for name, body in (
        ("nan", "image: m.pgm\nresolution: .nan\n"),
        ("tiny", "image: m.pgm\nresolution: 1e-9\n"),
        ("p2", "image: p2.pgm\nresolution: 0.05\n"),
        ("large", "image: large.pgm\nresolution: 0.05\n"),
    ):
        (d / f"{name}.yaml").write_text(body + "origin: [0, 0, 0]\n")
    for name in ("100mb.geojson", "100mb.pgm", "100mb-extra.yaml"):  # sparse: nothing to write
        with (d / name).open("wb") as f:
            f.truncate(100 << 20)
    laughs = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True)
    )
    (d / "bomb.yaml").write_text(laughs + "schedule: *i\n")
    (d / "deep.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: " + "[" * 100 + "]" * 100)
    (d / "100mb.yaml").write_text("image: 100mb.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    ok = str(d / "ok.geojson")
    return [
        ([str(d / "far.geojson")], "far.geojson: the nodes span 1e+07 m, over limits.max_extent_m"),
        (
            [str(d / "far.geojson"), "--extra", str(d / "big.yaml")],
            "far.geojson: its arcs need more than 50000 POMDP cells",
        ),
        ([str(d / "huge.geojson")], "coordinates [1e+308, -1e+308] are beyond"),
        ([ok, "--map", str(d / "nan.yaml")], "nan.yaml: resolution 'nan' is not a finite number"),
        ([ok, "--map", str(d / "tiny.yaml")], "tiny.yaml: resolution 1e-09 m per cell is outside"),
        ([ok, "--map", str(d / "p2.yaml")], "p2.pgm: a P2 pixel is not a number (b'x' at byte 11"),
        ([ok, "--map", str(d / "large.yaml")], ""),  # 16 MB of P2 text imports within 1 GiB
        ([str(d / "100mb.geojson")], "the graph file is 104857600 bytes, over limits.max_graph"),
        (
            [ok, "--map", str(d / "100mb.yaml")],
            "the map image is 104857600 bytes, over limits.max_map",
        ),
        (
            [ok, "--extra", str(d / "100mb-extra.yaml")],
            "104857600 bytes, over the limit of 1048576",
        ),
        ([ok, "--extra", str(d / "bomb.yaml")], "bomb.yaml: YAML aliases are not allowed"),
        ([ok, "--map", str(d / "deep.yaml")], "deep.yaml: nested deeper than 32 levels"),
    ]


def test_hostile_site_files_fail_in_one_line_within_a_gibibyte(tmp_path: Path) -> None:
    for args, fault in _hostile_cases(tmp_path):
        got = _limited_import(args)
        if not fault:
            assert got.returncode == 0, got.stderr
            continue
        assert got.returncode == 1 and "Traceback" not in got.stderr, got.stderr
        (line,) = got.stderr.strip().splitlines()
        assert line.startswith(f"sitcost: {tmp_path}") and fault in line, line


def test_world_import_prints_a_site_files_fault_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pipeline.interfaces.cli import main

    bad = tmp_path / "huge.geojson"
    bad.write_bytes(collection(node(1, 1e308, -1e308), node(2, 0, 0), edge(9, 1, 2)))
    assert main(["world", "import", str(bad), "--out", str(tmp_path / "w.yaml")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"sitcost: {bad}: feature 0 (node id 1): coordinates [1e+308")


@pytest.mark.parametrize(
    ("old", "new", "fault"),
    [
        ("x: 20.9, y: 0.0", "x: 1.0e+7, y: 0.0", "over site.limits max_cells"),
        ("x: 20.9, y: 0.0", "x: 1.0e+308, y: -1.0e+308", "over site.limits max_cells"),
        ("    - {edge: 104, from: 4, to: 5}", "    - {edge: 104, from: 77, to: 5}", "alias_ends"),
    ],
)
def test_a_hostile_site_world_spec_is_refused_before_it_is_compiled(
    old: str, new: str, fault: str
) -> None:
    text = shape_import("close_nodes").text
    assert old in text
    with pytest.raises(WorldSpecError, match=fault):
        parse_world(text.replace(old, new), "w.yaml")
