"""Bags no code of the pipeline wrote (the independent writer, tests/independent) on a
hand-made warehouse of parallel aisles 2 m apart and 0.6 m stubs, processed by the real
stages; the writer's truth beside them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from pipeline.core.paths import DataPaths
from pipeline.model.site import import_site
from pipeline.wiring.run import Settings, process_traces, raw_files
from tests.independent import graphs
from tests.independent.write import TRUTH_DIR, Job, write_dataset


def _no_skip_edges(fc: dict[str, Any]) -> dict[str, Any]:
    """The graph without its skip edges (an edge passing straight over another node)."""
    xy = {
        f["properties"]["id"]: f["geometry"]["coordinates"]
        for f in fc["features"]
        if f["geometry"]["type"] == "Point"
    }
    keep = []
    for f in fc["features"]:
        p = f["properties"]
        if f["geometry"]["type"] != "Point":
            a, b = xy[p["startid"]], xy[p["endid"]]
            over = [
                c
                for n, c in xy.items()
                if n not in (p["startid"], p["endid"])
                and abs(math.dist(a, c) + math.dist(c, b) - math.dist(a, b)) < 1e-6
            ]
            if over:
                continue
        keep.append(f)
    return {**fc, "features": keep}


@pytest.fixture(scope="session")
def warehouse(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """Four bags on a small warehouse (three aisles), processed into a dataset."""
    out = tmp_path_factory.mktemp("warehouse")
    fc = _no_skip_edges(graphs.warehouse(aisles=3, aisle_len=12.0, per_aisle=4))
    graph = out / "graph.geojson"
    graph.write_text(json.dumps(fc))
    write_dataset(Job(str(graph), str(out / "bags"), 5, 4, 7, None, True, 0.5), progress=False)
    site = import_site(graph, name="warehouse", timezone="America/New_York")
    world = out / "warehouse.yaml"
    world.write_text(site.text)
    dp = DataPaths(out / "data")
    dp.root.mkdir()
    (dp.root / "rosbag.yaml").write_text(f"world: {world}\n")
    ran = process_traces(dp, raw_files(out / "bags" / "raw"), Settings(), progress=False)
    assert {m.status for m in ran} == {"ok"}, [m.reason for m in ran]
    return dp


def truth_of(dp: DataPaths) -> dict[str, list[dict[str, Any]]]:
    """The writer's true traversals per trace (its run name)."""
    folder = dp.root.parent / "bags" / TRUTH_DIR
    return {
        p.stem: json.loads(p.read_text())["traversals"] for p in sorted(folder.glob("run-*.json"))
    }


def bag_of(dp: DataPaths, trace: str) -> Path:
    return dp.root.parent / "bags" / "raw" / trace
