"""`sitcost nav2 windows`: the layout the route server and the check read, ids that fit uint16,
complete requests, and nominal + adjustment = the static export at any instant."""

from __future__ import annotations

import itertools
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import dataset_world
from pipeline.interfaces.cli import main
from pipeline.interfaces.nav2 import Nav2ExportError
from pipeline.interfaces.nav2_srv import decode_request, encode_request
from pipeline.interfaces.nav2_windows import export_windows, window_graph
from pipeline.model import clock
from pipeline.model.costs import CostLookup, Situation
from pipeline.model.site import parse_graph, site_world

WEEK = ["--from", "2024-03-04T00:00", "--to", "2024-03-11T00:00"]


def run_windows(dp: DataPaths, out: Path, *extra: str) -> tuple[dict[str, Any], dict[str, Any]]:
    args = ["--data", str(dp.root), "nav2", "windows", *WEEK, "--out", str(out), *extra]
    assert main(args) == 0
    graph = orjson.loads((out / "graph.geojson").read_bytes())
    doc = orjson.loads((out / "windows.json").read_bytes())
    return graph, doc


def static_export(dp: DataPaths, when: str, out: Path) -> dict[tuple[int, str], float]:
    """Edge costs of `sitcost nav2 --when`, keyed by the windows graph's ids (via arc, direction)."""
    assert main(["--data", str(dp.root), "nav2", "--when", when, "--out", str(out)]) == 0
    feats = orjson.loads(out.read_bytes())["features"]
    return {
        (f["properties"]["metadata"]["arc"], f["properties"]["metadata"]["direction"]): f[
            "properties"
        ]["cost"]
        for f in feats
        if f["geometry"]["type"] == "LineString"
    }


def test_layout_and_ids(live_dataset: DataPaths, tmp_path: Path) -> None:
    graph, doc = run_windows(live_dataset, tmp_path / "w")
    world = dataset_world(live_dataset)
    assert doc["timezone"] == world.timezone == "America/New_York"
    nodes = [f for f in graph["features"] if f["geometry"]["type"] == "Point"]
    edges = [f for f in graph["features"] if f["geometry"]["type"] == "LineString"]
    ids = [f["properties"]["id"] for f in graph["features"]]
    assert len(set(ids)) == len(ids) and all(0 <= i <= 65535 for i in ids)
    assert len(nodes) == len(world.nodes) and len(edges) == 2 * len(world.arcs)
    for f in edges:
        p = f["properties"]
        assert p["overridable"] is True  # else the route server never runs its scorers
        assert type(p["metadata"]["abs_time_taken"]) is float  # TimeScorer casts to float
        assert p["metadata"]["abs_time_taken"] == p["metadata"]["sitcost_nominal_s"] > 0
        assert p["metadata"]["weight"] == 1.0
    text = (tmp_path / "w" / "graph.geojson").read_text()
    assert '"abs_time_taken":' in text.replace(" ", "")
    wins = doc["windows"]
    assert wins[0]["start"] == "2024-03-04T05:00:00Z"  # local midnight, EST
    assert wins[-1]["end"] == "2024-03-11T04:00:00Z"  # local midnight, EDT after the change
    assert all(a["end"] == b["start"] for a, b in itertools.pairwise(wins))
    assert len(wins) > 7  # every local midnight can change the day's features
    assert wins[0]["local"].startswith("2024-03-04T00:00:00")
    edge_ids = {f["properties"]["id"] for f in edges}
    listed = [[a["edgeid"] for a in w["request"]["adjust_edges"]] for w in wins]
    assert all(x == listed[0] for x in listed)  # complete: the same edges in every window
    assert set(listed[0]) <= edge_ids and listed[0] == sorted(listed[0])
    moved = {a["edgeid"] for w in wins for a in w["request"]["adjust_edges"] if a["cost"] != 0.0}
    assert set(listed[0]) == moved  # listed: the edges some window adjusts, and no other
    nominal = {f["properties"]["id"]: f["properties"]["metadata"]["abs_time_taken"] for f in edges}
    for w in wins:
        req = w["request"]
        assert req["closed_edges"] == [] and req["opened_edges"] == []
        assert all(nominal[a["edgeid"]] + a["cost"] > 0 for a in req["adjust_edges"])
        back = decode_request(encode_request(req))  # every request round-trips through CDR
        assert [a["edgeid"] for a in back["adjust_edges"]] == [
            a["edgeid"] for a in req["adjust_edges"]
        ]
        assert [a["cost"] for a in back["adjust_edges"]] == pytest.approx(
            [a["cost"] for a in req["adjust_edges"]], rel=1e-6, abs=1e-5
        )
    again = tmp_path / "again"
    run_windows(live_dataset, again)
    for name in ("graph.geojson", "windows.json"):
        assert (again / name).read_bytes() == (tmp_path / "w" / name).read_bytes()


def test_nominal_plus_adjustment_is_the_static_export(
    live_dataset: DataPaths, tmp_path: Path
) -> None:
    """At 1,000 random instants of the week, edge by edge (the CLI's files against the CLI's
    static export at a few of them; the export functions at all 1,000)."""
    graph, doc = run_windows(live_dataset, tmp_path / "w")
    world = dataset_world(live_dataset)
    lookup = CostLookup.load(live_dataset.costs)
    tz = doc["timezone"]
    key = {
        f["properties"]["id"]: (
            f["properties"]["metadata"]["arc"],
            f["properties"]["metadata"]["direction"],
        )
        for f in graph["features"]
        if f["geometry"]["type"] == "LineString"
    }
    nominal = {
        e: f
        for e, f in ((f["properties"]["id"], f["properties"]) for f in graph["features"])
        if e in key
    }
    starts = [clock.utc_ns(datetime.fromisoformat(w["local"][:19]), tz) for w in doc["windows"]]
    t0, t1 = starts[0], clock.utc_ns(datetime(2024, 3, 11), tz)
    rng = np.random.default_rng(7)
    instants = sorted(int(t) for t in rng.integers(t0, t1, size=1000))
    worst = 0.0
    for k, t in enumerate(instants):
        w = doc["windows"][int(np.searchsorted(starts, t, side="right")) - 1]
        adj = {a["edgeid"]: a["cost"] for a in w["request"]["adjust_edges"]}
        when = clock.local_datetime(t, tz).replace(microsecond=0)
        if k % 100 == 0:
            want = static_export(live_dataset, when.isoformat(), tmp_path / "static.geojson")
        else:
            weights = lookup.weights(Situation(when, 35.0), sorted(world.arcs)).weights
            g = window_graph(world, weights, 35.0)
            want = {
                key[f["properties"]["id"]]: f["properties"]["cost"]
                for f in g["features"]
                if f["geometry"]["type"] == "LineString"
            }
        for e, (arc, direction) in key.items():
            got = nominal[e]["metadata"]["abs_time_taken"] + adj.get(e, 0.0)
            worst = max(worst, abs(got - want[arc, direction]) / want[arc, direction])
    assert worst <= 1e-3


def site(ids: tuple[int, ...]) -> Any:
    """A three-node site with edges 1->2, 2->1, 3->1 (and a self-loop 2->2 if a fourth id)."""
    feats = [
        {
            "type": "Feature",
            "properties": {"id": i},
            "geometry": {"type": "Point", "coordinates": xy},
        }
        for i, xy in ((1, [0.0, 0.0]), (2, [3.0, 0.0]), (3, [0.0, 4.0]))
    ] + [
        {
            "type": "Feature",
            "properties": {"id": i, "startid": s, "endid": e},
            "geometry": {"type": "MultiLineString", "coordinates": []},
        }
        for i, (s, e) in zip(ids, ((1, 2), (2, 1), (3, 1), (2, 2)), strict=False)
    ]
    text = orjson.dumps({"type": "FeatureCollection", "features": feats})
    return site_world(parse_graph(text, "g.geojson"), name="g").world


def test_a_site_keeps_its_own_ids_and_big_ones_are_refused(live_dataset: DataPaths) -> None:
    lookup = CostLookup.load(live_dataset.costs)
    t0 = clock.utc_ns(datetime(2024, 3, 4), "UTC")
    small = export_windows(site((7, 8, 9)), lookup, t0, t0 + 86400 * 10**9, 30.0)
    assert set(small.nominal) == {7, 8, 9}
    assert all(r["adjust_edges"] == [] for r in small.requests)  # no tree for its arcs
    loop = export_windows(site((7, 8, 9, 11)), lookup, t0, t0 + 86400 * 10**9, 30.0)
    assert set(loop.nominal) == {7, 8, 9, 11} and loop.nominal[11] == 0.0  # set aside
    assert all(r["adjust_edges"] == [] for r in loop.requests)
    with pytest.raises(Nav2ExportError, match=r"1 edge ids above 65535 \(70000\).*uint16"):
        export_windows(site((7, 8, 70000)), lookup, t0, t0 + 86400 * 10**9, 30.0)


def test_plain_nav2_still_needs_when_and_out(
    live_dataset: DataPaths, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--data", str(live_dataset.root), "nav2", "--out", "x.geojson"]) == 2
    assert "--when required" in capsys.readouterr().err


def test_windows_and_scenes_of_a_bucket_are_the_local_ones(
    live_dataset: DataPaths, s3_root: str, tmp_path: Path
) -> None:
    from pipeline.core.store import Store
    from pipeline.interfaces.commands.root import copy_root

    list(copy_root(live_dataset.root, Store(s3_root)))
    for name, root in (("here", str(live_dataset.root)), ("there", s3_root)):
        out = tmp_path / name
        assert main(["--data", root, "nav2", "windows", *WEEK, "--out", str(out / "w")]) == 0
        when = ["--when", "2024-03-06T12:15", "--out", str(out / "graph.geojson")]
        assert main(["--data", root, "nav2", *when]) == 0
        scene = ["--day", "2024-03-06", "--every", "240", "--out", str(out / "day.mcap")]
        assert main(["--data", root, "scene", *scene]) == 0
    here = {
        p.relative_to(tmp_path / "here"): p.read_bytes() for p in (tmp_path / "here").rglob("*.*")
    }
    there = {
        p.relative_to(tmp_path / "there"): p.read_bytes() for p in (tmp_path / "there").rglob("*.*")
    }
    assert len(here) == 4 and there == here
