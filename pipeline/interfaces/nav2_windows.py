"""A week (any range) of learned costs for a running Nav2 route server: ``sitcost nav2 windows``.

``DIR/graph.geojson`` is the route graph of :func:`pipeline.interfaces.nav2.route_graph_geojson`
at weight 1 (every edge's nominal seconds under ``metadata.abs_time_taken``, a float, and
``metadata.sitcost_nominal_s``, a tag that nav2_route's TimeMarker operation never overwrites),
every edge ``overridable`` so that the route server sums its edge scorers (TimeScorer +
DynamicEdgesScorer). ``DIR/windows.json`` cuts [T0, T1) where the lookup's answer changes
(:mod:`pipeline.model.windows`); each window carries one complete nav2_msgs/srv/DynamicEdges
request: every edge that any window adjusts is listed, with adjustment = the learned expected
seconds that ``sitcost nav2 --when T`` exports for any T in the window, minus the nominal time
(0.0 where they agree), in seconds rounded to the microsecond. Adjustments persist in the route server until overwritten, so a complete
request gives the same costs whatever window was sent before.

Ids: an imported site keeps its own node and edge ids. Another world's ids, which the static
export draws from 0..2^31, are renumbered to fit nav2_msgs' uint16 fields (DynamicEdges' edge
ids, ComputeRoute's node ids): edge ``2 x arc id`` (+1 reverse), node ``32768 + CRC-32 of the
name mod 32768`` (a collision takes the next free id in name order). An edge id above 65535 is
refused with a reason before anything is written.
"""

from __future__ import annotations

import argparse
import zlib
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import orjson

from pipeline.core.atomic import write_atomic, write_json
from pipeline.interfaces.nav2 import (
    EDGE_BASE,
    Nav2ExportError,
    node_ids,
    route_graph_geojson,
)
from pipeline.interfaces.nav2_srv import SERVICE, SERVICE_TYPE, UINT16_MAX, check_request
from pipeline.model import clock
from pipeline.model.costs import DEFAULT_WEIGHT, CostLookup
from pipeline.model.planner import arc_time_s
from pipeline.model.windows import Window, windows
from pipeline.model.world import World

__all__ = [
    "NODE_BASE",
    "TIME_TAG",
    "LiveExport",
    "edge_costs",
    "export_windows",
    "register",
    "window_graph",
    "write_export",
]

TIME_TAG = "abs_time_taken"  # TimeScorer's default time_tag
OWN_TAG = "sitcost_nominal_s"  # the same nominal seconds, under a tag TimeMarker leaves alone
NODE_BASE = 1 << 15  # renumbered node ids: 32768..65535; edge ids below


@dataclass(frozen=True)
class LiveExport:
    """The graph (GeoJSON dict), its nominal seconds per edge id, and the windows' requests."""

    graph: dict[str, Any]
    nominal: dict[int, float]
    windows: list[Window]
    requests: list[dict[str, Any]]


def _renumber(world: World, graph: dict[str, Any]) -> dict[str, Any]:
    """The static export's ids mapped into uint16 (module docstring), for a world not imported."""
    old_nodes = node_ids(world)
    new_nodes: dict[int, int] = {}
    taken: set[int] = set()
    for name in sorted(old_nodes):
        nid = NODE_BASE + zlib.crc32(name.encode()) % NODE_BASE
        while nid in taken:
            nid = NODE_BASE + (nid + 1 - NODE_BASE) % NODE_BASE
        taken.add(nid)
        new_nodes[old_nodes[name]] = nid
    feats = []
    for f in graph["features"]:
        p = dict(f["properties"])
        if f["geometry"]["type"] == "Point":
            p["id"] = new_nodes[p["id"]]
        else:
            eid = p["id"] - EDGE_BASE
            if not 0 <= eid < NODE_BASE:
                raise Nav2ExportError(
                    f"world {world.name}: arc {p['metadata']['arc']} gives edge id {eid}, above "
                    f"{NODE_BASE - 1}: arc ids must be below {NODE_BASE // 2} for uint16 ids"
                )
            p["id"] = eid
            p["startid"], p["endid"] = new_nodes[p["startid"]], new_nodes[p["endid"]]
        feats.append({**f, "properties": p})
    return {**graph, "features": feats}


def _edge_features(graph: dict[str, Any]) -> list[dict[str, Any]]:
    return [f for f in graph["features"] if f["geometry"]["type"] == "LineString"]


def window_graph(
    world: World, weights: dict[int, float], speed_cm_s: float, frame: str = "map"
) -> dict[str, Any]:
    """The export's route graph under ``weights`` with this module's ids, every edge
    overridable (empty ``weights``: the nominal graph)."""
    graph = route_graph_geojson(world, weights, speed_cm_s, frame, overridable=True)
    return graph if world.site is not None else _renumber(world, graph)


def edge_costs(graph: dict[str, Any]) -> dict[int, float]:
    """Edge id -> ``cost`` (s) of a route graph."""
    return {
        int(f["properties"]["id"]): float(f["properties"]["cost"]) for f in _edge_features(graph)
    }


def _edge_arcs(graph: dict[str, Any]) -> dict[int, list[int]]:
    """Edge id -> the arcs whose times its cost sums (``metadata.arc``, or ``arcs`` for an
    edge over a chain of arcs; none for an edge the site import set aside, of cost 0)."""
    out = {}
    for f in _edge_features(graph):
        meta = f["properties"]["metadata"]
        got = meta.get("arcs", meta.get("arc"))
        arcs = [] if got is None else [int(a) for a in got] if isinstance(got, list) else [got]
        out[int(f["properties"]["id"])] = arcs
    return out


def _check_ids(world: World, nominal: dict[int, float]) -> None:
    big = sorted(e for e in nominal if not 0 <= e <= UINT16_MAX)
    if big:
        shown = ", ".join(map(str, big[:5])) + (" ..." if len(big) > 5 else "")
        raise Nav2ExportError(
            f"world {world.name}: {len(big)} edge ids above {UINT16_MAX} ({shown}): "
            "nav2_msgs/srv/DynamicEdges carries uint16 edge ids, renumber the site's graph"
        )


def export_windows(
    world: World,
    lookup: CostLookup,
    t0_ns: int,
    t1_ns: int,
    speed_cm_s: float,
    frame: str = "map",
) -> LiveExport:
    """The nominal graph and one complete DynamicEdges request per window of [t0, t1)."""
    graph = window_graph(world, {}, speed_cm_s, frame)
    for f in _edge_features(graph):
        f["properties"]["metadata"][OWN_TAG] = f["properties"]["metadata"][TIME_TAG]
    nominal = edge_costs(graph)
    _check_ids(world, nominal)
    wins = windows(lookup, sorted(world.arcs), world.timezone, t0_ns, t1_ns, speed_cm_s)
    chains = _edge_arcs(graph)
    adjust = []
    for w in wins:
        # the export's cost of each edge (route_graph_geojson), without building its graph
        t = {
            a: arc_time_s(world.arcs[a], w.weights.get(a, DEFAULT_WEIGHT), speed_cm_s)
            for a in world.arcs
        }
        adjust.append({e: sum(t[a] for a in chains[e]) - nominal[e] for e in nominal})
    ever = sorted({e for a in adjust for e, v in a.items() if v != 0.0})
    requests = []
    for i, a in enumerate(adjust):
        low = min((e for e in a if chains[e]), key=lambda e: nominal[e] + a[e], default=None)
        if low is not None and nominal[low] + a[low] <= 0:
            raise Nav2ExportError(f"window {i}: edge {low}'s learned time is not positive")
        req: dict[str, Any] = {
            "closed_edges": [],
            "opened_edges": [],
            "adjust_edges": [{"edgeid": e, "cost": round(a[e], 6)} for e in ever],
        }
        check_request(req, f"window {i}")
        requests.append(req)
    return LiveExport(graph, nominal, wins, requests)


def utc_iso(t_ns: int) -> str:
    """ISO 8601 UTC with a ``Z`` (whole seconds unless the instant has a fraction)."""
    t = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=t_ns // 1000)
    spec = "seconds" if t_ns % 1_000_000_000 == 0 else "microseconds"
    return t.isoformat(timespec=spec).replace("+00:00", "Z")


def windows_doc(world: World, export: LiveExport, speed_cm_s: float) -> dict[str, Any]:
    """windows.json: the check's layout (timezone, windows[start, end, local, request]) plus
    what the sender needs (service, graph, time tag)."""
    tz = world.timezone
    return {
        "timezone": tz,
        "world": world.name,
        "graph": "graph.geojson",
        "service": SERVICE,
        "service_type": SERVICE_TYPE,
        "time_tag": TIME_TAG,
        "speed_cm_s": speed_cm_s,
        "windows": [
            {
                "start": utc_iso(w.start_ns),
                "end": utc_iso(w.end_ns),
                "local": clock.local_iso(w.start_ns, tz),
                "request": req,
            }
            for w, req in zip(export.windows, export.requests, strict=True)
        ],
    }


def write_export(out: Path, world: World, export: LiveExport, speed_cm_s: float) -> None:
    """Write ``out/graph.geojson`` and ``out/windows.json`` atomically (sorted keys; the
    windows without indentation: a week of a large site's requests is tens of MB indented)."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "graph.geojson", export.graph)
    doc = orjson.dumps(windows_doc(world, export, speed_cm_s), option=orjson.OPT_SORT_KEYS)
    write_atomic(out / "windows.json", doc + b"\n")


# ------------------------------------------------------------------------------- the command
def cmd_windows(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.interfaces.commands.base import data_root, load_lookup

    dp = data_root(args)
    world = dataset_world(dp, args.world)
    from pipeline.interfaces.args import site_time

    start, end = (site_time(t, world.timezone) for t in (args.start, args.end))
    t0, t1 = clock.utc_ns(start, world.timezone), clock.utc_ns(end, world.timezone)
    export = export_windows(world, load_lookup(dp), t0, t1, args.speed, args.frame)
    write_export(Path(args.out), world, export, args.speed)
    n = len(export.requests[0]["adjust_edges"]) if export.requests else 0
    print(
        f"wrote {args.out}: {len(export.windows)} windows from {start} to {end} "
        f"({world.timezone}), {n} edges adjusted in each request, {len(export.nominal)} edges"
    )
    return 0


def register(nav2: argparse.ArgumentParser) -> None:
    """Add ``windows`` under the ``nav2`` command's parser."""
    from pipeline.interfaces.args import finite_positive, when_arg

    sub = nav2.add_subparsers(dest="nav2_command", metavar="{windows}")
    s = sub.add_parser(
        "windows",
        help="a range's learned costs as DynamicEdges requests for a running route server",
        description="Write DIR/graph.geojson (nominal times, for TimeScorer) and "
        "DIR/windows.json (one complete nav2_msgs/srv/DynamicEdges request per window of "
        "constant learned costs in [--from, --to)).",
    )
    s.add_argument(
        "--from",
        dest="start",
        metavar="T0",
        required=True,
        type=when_arg,
        help="first instant, the site's local time, ISO 8601 (2024-03-04T00:00; with a UTC "
        "offset it is converted)",
    )
    s.add_argument(
        "--to",
        dest="end",
        metavar="T1",
        required=True,
        type=when_arg,
        help="end (excluded), the site's local time, ISO 8601",
    )
    s.add_argument("--out", metavar="DIR", required=True, help="output folder")
    s.add_argument("--speed", type=finite_positive, default=35.0, help="commanded speed, cm/s (35)")
    s.add_argument("--frame", default="map", help="frame of the node coordinates (map)")
    s.add_argument("--world", help="which world, if the dataset has several")
    s.set_defaults(fn=cmd_windows)
