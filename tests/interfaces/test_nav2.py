"""The nav2 route-server graph: required fields on every feature, unique and stable ids, Nav2's
metadata keys; and the scene of the costs through a day, as Foxglove reads it."""

from __future__ import annotations

import itertools
import math
import shutil
from datetime import UTC, date, datetime
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import jsonschema
import orjson
import pytest
from mcap.reader import make_reader

import pipeline
from pipeline.core.paths import DataPaths
from pipeline.formats.foxglove import COST_RGBA
from pipeline.formats.trace import schema_text
from pipeline.interfaces.cli import main
from pipeline.interfaces.nav2 import (
    SCENE_TOPIC,
    day_instants,
    edge_id,
    node_ids,
    route_graph_geojson,
    scene_mcap,
    scene_messages,
    write_route_graph,
)
from pipeline.model.costs import CostLookup
from pipeline.model.planner import arc_time_s
from pipeline.model.world import World, parse_world
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le
from tests.foxglove_js import installed, read_with_foxglove
from tests.site_graphs import SHAPES


def test_graph_has_the_fields_nav2_reads(tmp_path: Path) -> None:
    world = le.world()
    weights = {12: 4.0, 13: 4.0}
    graph = route_graph_geojson(world, weights, speed_cm_s=35.0)
    assert graph["type"] == "FeatureCollection"
    nodes = [f for f in graph["features"] if f["geometry"]["type"] == "Point"]
    edges = [f for f in graph["features"] if f["geometry"]["type"] == "LineString"]
    assert len(nodes) == len(world.nodes) and len(edges) == 2 * len(world.arcs)
    ids = [f["properties"]["id"] for f in graph["features"]]
    assert len(set(ids)) == len(ids) and all(isinstance(i, int) and i >= 0 for i in ids)
    by_id = {f["properties"]["id"]: f for f in nodes}
    names = node_ids(world)
    for f in nodes:
        n = world.nodes[f["properties"]["metadata"]["name"]]
        assert names[n.id] == f["properties"]["id"]
        assert f["geometry"]["coordinates"] == [n.x, n.y] and f["properties"]["frame"] == "map"
    directed = set()
    for f in edges:
        p = f["properties"]
        assert {"id", "startid", "endid", "cost", "overridable", "metadata"} <= set(p)
        arc = world.arcs[p["metadata"]["arc"]]
        start, end = by_id[p["startid"]], by_id[p["endid"]]
        assert f["geometry"]["coordinates"] == [
            start["geometry"]["coordinates"],
            end["geometry"]["coordinates"],
        ]
        ends = {start["properties"]["metadata"]["name"], end["properties"]["metadata"]["name"]}
        assert ends == {arc.u, arc.v}
        assert p["cost"] == pytest.approx(arc_time_s(arc, weights.get(arc.id, 1.0), 35.0))
        assert p["cost"] > 0 and p["overridable"] is False
        # Nav2's own keys, in Nav2's units: seconds and metres per second
        assert p["metadata"]["abs_time_taken"] == p["cost"]
        assert p["metadata"]["abs_speed_limit"] == pytest.approx(0.35)
        directed.add((p["startid"], p["endid"]))
    assert len(directed) == len(edges)  # both directions of every arc, no duplicates
    lobby = next(f for f in edges if f["properties"]["metadata"]["arc"] == 12)
    assert lobby["properties"]["metadata"]["weight"] == 4.0
    out = write_route_graph(tmp_path / "graph.geojson", graph)
    assert orjson.loads(out.read_bytes()) == graph
    again = write_route_graph(
        tmp_path / "again.geojson", route_graph_geojson(world, dict(weights), 35.0)
    )
    assert again.read_bytes() == out.read_bytes()


def test_frame_and_overridable_options() -> None:
    graph = route_graph_geojson(le.world(), {}, 35.0, frame="site_map", overridable=True)
    props = [f["properties"] for f in graph["features"]]
    assert {p["frame"] for p in props if "frame" in p} == {"site_map"}
    assert {p["overridable"] for p in props if "overridable" in p} == {True}


def test_ids_are_stable_when_the_world_gains_a_node() -> None:
    world = le.world()
    text = world.source.replace(
        "\narcs:\n",
        "\n  - {id: AAA_new, x: 8, y: 9, kind: room}\narcs:\n  - {id: 999, from: AAA_new, to: O1, type: door, corridor: A}\n",
        1,
    )
    assert "AAA_new" in text
    grown = parse_world(text, "grown")
    assert "AAA_new" in grown.nodes and 999 in grown.arcs
    before, after = node_ids(world), node_ids(grown)
    assert {n: after[n] for n in before} == before

    def edge_ids(w: World) -> dict[tuple[int, str], int]:
        props = [f["properties"] for f in route_graph_geojson(w, {}, 35.0)["features"]]
        return {
            (p["metadata"]["arc"], p["metadata"]["direction"]): p["id"]
            for p in props
            if "arc" in p["metadata"]
        }

    old_edges, new_edges = edge_ids(world), edge_ids(grown)
    assert {k: new_edges[k] for k in old_edges} == old_edges
    assert new_edges[(999, "forward")] == edge_id(999, False)


@pytest.fixture(scope="module")
def lobby_lookup(small_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The six processed traces (for their world) and the lobby events, trained."""
    root = tmp_path_factory.mktemp("nav2") / "lobby"
    shutil.copytree(small_dataset.root, root, ignore=shutil.ignore_patterns("raw"))
    dp = le.write_dataset(root)
    train_stage(dp)
    return dp


def test_scene_through_a_day_turns_the_lobby_red_at_lunch(
    lobby_lookup: DataPaths, tmp_path: Path
) -> None:
    world = le.world()
    lookup = CostLookup.load(lobby_lookup.costs)
    day = date(2025, 3, 5)  # a Wednesday
    msgs = scene_messages(world, lookup, day, every_min=15)
    assert len(msgs) == 96
    validator = jsonschema.Draft202012Validator(orjson.loads(schema_text("foxglove.SceneUpdate")))
    colour: dict[str, tuple[float, ...]] = {}
    for i, (t_ns, scene) in enumerate(msgs):
        if i % 12 == 0:  # a sample here (slow in Python); Foxglove's reader checks all below
            validator.validate(scene)
        local = datetime.fromtimestamp(t_ns / 1e9, tz=UTC).astimezone(ZoneInfo(world.timezone))
        arc12 = next(e for e in scene["entities"] if e["id"] == "arc-12")
        c = arc12["lines"][0]["color"]
        colour[f"{local:%H:%M}"] = (c["r"], c["g"], c["b"], c["a"])
        meta = {kv["key"]: kv["value"] for kv in arc12["metadata"]}
        assert float(meta["cost_s"]) > 0
    # log times are UTC instants of the local day: midnight in New York is 05:00 UTC (EST)
    assert datetime.fromtimestamp(msgs[0][0] / 1e9, tz=UTC).hour == 5
    assert colour["12:15"] == COST_RGBA[3] and colour["09:00"] == COST_RGBA[0]
    out = scene_mcap(tmp_path / "scene.mcap", world, msgs)
    again = scene_mcap(tmp_path / "again.mcap", world, scene_messages(world, lookup, day))
    assert out.read_bytes() == again.read_bytes()
    with open(out, "rb") as f:
        got = [(m.log_time, c.topic) for _, c, m in make_reader(f).iter_messages()]
    assert got == [(t, SCENE_TOPIC) for t, _ in msgs]
    node = shutil.which("node")
    if node is not None and installed():
        assert read_with_foxglove(node, [out])["messages"] == {"foxglove.SceneUpdate": 96}


def test_a_dst_day_has_its_real_length() -> None:
    zone = le.world().timezone
    assert len(day_instants(date(2024, 3, 10), zone, 15)) == 23 * 4  # spring forward
    assert len(day_instants(date(2024, 11, 3), zone, 15)) == 25 * 4  # fall back
    assert len(day_instants(date(2024, 3, 11), zone, 60)) == 24


def test_version_and_scene_command(
    lobby_lookup: DataPaths, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"sitcost {pipeline.__version__}"
    out = tmp_path / "scene.mcap"
    args = ["--data", str(lobby_lookup.root), "scene", "--day", "2024-03-06", "--every", "60"]
    assert main([*args, "--out", str(out)]) == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().library == f"sitcost {pipeline.__version__}"
        assert sum(1 for _ in reader.iter_messages()) == 24
    assert main([*args[:4], "not-a-day", "--out", str(out)]) == 2
    assert "not-a-day" in capsys.readouterr().err


# --- an imported site: costs go back onto the very graph it came from ------------------------


def test_imported_depot_exports_onto_its_own_node_and_edge_ids() -> None:
    from pipeline.core.paths import SHARED_DATA
    from pipeline.model.site import parse_graph, site_world
    from pipeline.model.world import load_world

    source = SHARED_DATA / "nav2" / "depot_graph.geojson"
    if not source.exists():
        pytest.skip(f"{source} not available")
    world = load_world("depot")
    weights = {10000: 3.0}
    graph = route_graph_geojson(world, weights, speed_cm_s=45.0)
    original = orjson.loads(source.read_bytes())["features"]
    first: dict[int, Any] = {}
    for f in original:
        first.setdefault(f["properties"]["id"], f)
    out = {f["properties"]["id"]: f for f in graph["features"]}
    assert len(out) == len(graph["features"])  # ids unique over nodes and edges
    assert set(out) == set(first)  # every original node and edge id, nothing else
    for i, f in out.items():
        src = first[i]
        assert f["geometry"]["type"] == (
            "Point" if "startid" not in src["properties"] else "LineString"
        )
        if "startid" in src["properties"]:
            p = f["properties"]
            assert (p["startid"], p["endid"]) == (
                src["properties"]["startid"],
                src["properties"]["endid"],
            )
            assert p["cost"] > 0 and p["overridable"] is False
        else:
            assert f["geometry"]["coordinates"] == src["geometry"]["coordinates"]
    # both directions of the weighted arc carry its cost
    costs = [out[e]["properties"]["cost"] for e in (10000, 10001)]
    assert costs == [pytest.approx(arc_time_s(world.arcs[10000], 3.0, 45.0))] * 2
    # nav2's loader rules hold, and importing the export gives the same arcs back
    again = site_world(parse_graph(orjson.dumps(graph), "export.geojson"), name="depot").world
    assert {(a.id, a.u, a.v, a.forward, a.reverse) for a in again.arcs.values()} == {
        (a.id, a.u, a.v, a.forward, a.reverse) for a in world.arcs.values()
    }


def test_one_way_arc_exports_its_one_edge() -> None:
    from pipeline.model.site import parse_graph, site_world

    feats = [
        {
            "type": "Feature",
            "properties": {"id": i},
            "geometry": {"type": "Point", "coordinates": xy},
        }
        for i, xy in ((1, [0.0, 0.0]), (2, [2.5, 1.0]), (3, [0.0, 3.0]))
    ] + [
        {
            "type": "Feature",
            "properties": {"id": i, "startid": s, "endid": e},
            "geometry": {"type": "MultiLineString", "coordinates": []},
        }
        for i, s, e in ((7, 1, 2), (8, 2, 1), (9, 3, 1))
    ]
    text = orjson.dumps({"type": "FeatureCollection", "features": feats})
    world = site_world(parse_graph(text, "g.geojson"), name="g").world
    graph = route_graph_geojson(world, {}, speed_cm_s=30.0)
    edges = {
        f["properties"]["id"]: f["properties"]
        for f in graph["features"]
        if "startid" in f["properties"]
    }
    assert set(edges) == {7, 8, 9}
    assert (edges[9]["startid"], edges[9]["endid"]) == (3, 1)


# --- every graph comes back: ids, lengths, directions -----------------------------------------

ROUND_TRIP = ["depot_graph.geojson", "turtlebot3_graph.geojson", "sample_graph.geojson"]


def _source(name: str) -> dict[str, Any]:
    from pipeline.core.paths import SHARED_DATA

    if name in SHAPES:
        return SHAPES[name]()
    path = SHARED_DATA / "nav2" / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    return dict(orjson.loads(path.read_bytes()))


def _length(coords: list[list[float]]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(coords))


@pytest.mark.parametrize("name", ROUND_TRIP + sorted(SHAPES))
def test_every_graph_round_trips_through_import_and_export(name: str) -> None:
    from pipeline.model.site import parse_graph, site_world

    src = _source(name)
    world = site_world(parse_graph(orjson.dumps(src), name), name="g").world
    weights = {a: 1.0 + (a % 7) / 10 for a in world.arcs}
    graph = route_graph_geojson(world, weights, speed_cm_s=50.0)
    ids = [f["properties"]["id"] for f in graph["features"]]
    assert len(ids) == len(set(ids))  # none twice
    orig: dict[int, Any] = {}
    for f in src["features"]:
        orig.setdefault(f["properties"]["id"], f)
    assert set(ids) == set(orig)  # none invented, none lost
    where = {f["properties"]["id"]: f["geometry"]["coordinates"] for f in src["features"]
             if f["geometry"]["type"] == "Point"}  # fmt: skip
    for f in graph["features"]:
        p, o = f["properties"], orig[f["properties"]["id"]]
        if f["geometry"]["type"] == "Point":
            assert math.dist(f["geometry"]["coordinates"], o["geometry"]["coordinates"][:2]) < 1e-3
            continue
        q = o["properties"]
        # direction: from its own start node to its own end node
        assert (p["startid"], p["endid"]) == (q["startid"], q["endid"])
        # length: its nodes' distance (a split edge's way bends by at most 5 cm at a node)
        straight = math.dist(where[q["startid"]][:2], where[q["endid"]][:2])
        assert _length(f["geometry"]["coordinates"]) == pytest.approx(straight, abs=0.01)
        if q["startid"] == q["endid"]:
            assert p["cost"] == 0.0 and p["metadata"]["set_aside"]
            continue
        arcs = p["metadata"].get("arcs", [p["metadata"]["arc"]])
        want = sum(arc_time_s(world.arcs[a], weights[a], 50.0) for a in arcs)
        assert p["cost"] == pytest.approx(want) and p["metadata"]["length_m"] == pytest.approx(
            straight, abs=0.01
        )
    # importing the export gives the same world graph back
    again = site_world(parse_graph(orjson.dumps(graph), name), name="g").world
    assert {(a.id, a.u, a.v, a.forward, a.reverse) for a in again.arcs.values()} == {
        (a.id, a.u, a.v, a.forward, a.reverse) for a in world.arcs.values()
    }
    assert again.chains == world.chains
    assert world.site is not None and again.site is not None
    assert again.site.set_aside == world.site.set_aside


def test_a_skip_edge_costs_its_chain() -> None:
    from pipeline.model.site import parse_graph, site_world
    from tests.site_graphs import skip_edges

    world = site_world(parse_graph(orjson.dumps(skip_edges()), "s.geojson"), name="s").world
    graph = route_graph_geojson(world, {10000: 2.0}, speed_cm_s=50.0)
    edges = {f["properties"]["id"]: f["properties"] for f in graph["features"]
             if "startid" in f["properties"]}  # fmt: skip
    skip, near, far = edges[10004], edges[10000], edges[10002]  # 2-13 over 1; 2-1; 1-13
    assert (skip["startid"], skip["endid"]) == (2, 13)
    assert skip["cost"] == pytest.approx(near["cost"] + far["cost"])
    assert near["cost"] == pytest.approx(4.0 * 100 / 50 * 2.0)  # 4 m at 0.5 m/s, weight 2
    assert skip["metadata"]["arcs"] == [10000, 10002]
    assert skip["metadata"]["weight"] == pytest.approx((4 * 2.0 + 6 * 1.0) / 10)
