"""A situation's learned costs as a route graph for the ROS 2 Navigation2 route server.

The format is the one nav2_route's GeoJSON graph loader reads: a FeatureCollection whose Point
features are nodes (``properties.id``, coordinates [x, y] in the ``frame``) and whose LineString
features are directed edges (``properties.id``, ``startid``, ``endid``, ``cost``, ``overridable``,
``metadata``). IDs are unsigned integers, unique over nodes and edges together. Our arcs are
undirected and nav2 edges are directed, so every arc becomes two edges, forward (u -> v as in the
world spec) and reverse, with the same cost: the expected travel time in seconds. With
``overridable: false`` (the default) the route server uses the file's cost; ``true`` lets its
edge scorer plugins re-score the edge. Edge metadata carry Nav2's own keys in Nav2's units:
``abs_time_taken`` (s, the learned expected time that TimeScorer reads) and ``abs_speed_limit``
(m/s, the robot's nominal commanded speed, which TimeScorer and speed-limit handling read),
besides our ``weight``, ``length_m`` and ``speed_cm_s``.

A world imported from a nav2_route graph (pipeline/model/site/) is exported onto that very
graph: its nodes (and the aliases merged into them) and edges keep their original ids, and a
one-way arc gives only its one edge. An edge the import split at the nodes it passes through (a
chain) is written once, under its own id, from its first node to its last along the chain's
nodes, its cost the chain's arcs' summed; an edge the import set aside (a self-loop) is written
back with cost 0; an edge from or to a node merged into another keeps its own start and end ids. Other worlds get ids that are stable when the world gains (or
loses) a node or an arc: a node's id is derived from its name (CRC-32 modulo 2^30, a collision
resolved by the next free id in name order), an edge's from its arc id (2^30 + 2 x arc id, + 1
for reverse). The names and arc ids are kept in ``metadata``.

``scene_mcap`` writes the sibling view for Foxglove: an MCAP of foxglove.SceneUpdate messages of
the route graph through one local day, every ``every_min`` minutes, each logged at that instant
in UTC, arcs coloured by cost class with their expected seconds in the entity metadata, and a
clock label, so that scrubbing the timeline shows the lobby turn red at lunch.
"""

from __future__ import annotations

import io
import zlib
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from pathlib import Path
from typing import Any

import orjson
from mcap.writer import CompressionType, Writer

import pipeline
from pipeline.core.atomic import write_atomic, write_json
from pipeline.core.errors import SitcostError
from pipeline.formats import foxglove
from pipeline.formats.trace import schema_text
from pipeline.model import clock
from pipeline.model.costs import DEFAULT_WEIGHT, CostLookup, Situation
from pipeline.model.planner import arc_time_s
from pipeline.model.world import World

NODE_SPACE = 1 << 30  # node ids in [0, 2^30), edge ids from 2^30: all fit Nav2's unsigned ints
EDGE_BASE = NODE_SPACE
SCENE_TOPIC = "/route_graph/costs"


class Nav2ExportError(SitcostError):
    """A world or option that cannot be exported as a Nav2 route graph."""


# --- ids: an imported world's own, else numbered here ----------------------------------------


def node_ids(world: World) -> dict[str, int]:
    """Integer node id of every node name: an imported world's nav2 ids, else from the name
    alone (see the module docstring)."""
    if world.site is not None:
        return {name: world.nodes[name].nav2_id for name in sorted(world.nodes)}
    out: dict[str, int] = {}
    taken: set[int] = set()
    for name in sorted(world.nodes):
        nid = zlib.crc32(name.encode()) % NODE_SPACE
        while nid in taken:  # a CRC collision (about 1 in 10^6 for a thousand nodes)
            nid = (nid + 1) % NODE_SPACE
        taken.add(nid)
        out[name] = nid
    return out


def edge_id(arc_id: int, reverse: bool) -> int:
    """Integer id of an arc's forward (u -> v) or reverse edge in a world not imported."""
    if not 0 <= arc_id < (NODE_SPACE >> 1):
        raise Nav2ExportError(f"arc id {arc_id} is outside 0..{(NODE_SPACE >> 1) - 1}")
    return EDGE_BASE + 2 * arc_id + int(reverse)


def alias_ids(world: World) -> dict[int, str]:
    """The nav2 node ids merged into another node at the same place (id -> node name)."""
    return {i: n.id for n in world.nodes.values() for i in n.aliases}


def edge_ids(world: World) -> dict[int, tuple[tuple[int, ...], tuple[int, ...]]]:
    """nav2 edge ids of every arc that are that arc alone, (u -> v ids, v -> u ids): an imported
    world's own (its chains' edges are in :func:`nav2_edges`), else :func:`edge_id` of the arc
    id forward and reverse."""
    if world.site is not None:
        return {
            aid: (
                tuple(e for e in a.forward if e not in world.chains),
                tuple(e for e in a.reverse if e not in world.chains),
            )
            for aid, a in world.arcs.items()
        }
    return {aid: ((edge_id(aid, False),), (edge_id(aid, True),)) for aid in sorted(world.arcs)}


@dataclass(frozen=True)
class Nav2Edge:
    """One directed nav2 edge of the export: its nodes (names) and the arcs it runs along."""

    id: int
    path: tuple[str, ...]  # node names from its start to its end (two unless a chain)
    arcs: tuple[int, ...]  # arc ids along it, in order; () for a set-aside edge
    ends: tuple[int, int] | None = None  # nav2 start and end ids of a set-aside edge
    reason: str = ""  # why a set-aside edge has no arc


def nav2_edges(world: World) -> list[Nav2Edge]:
    """Every nav2 edge of the world's graph, once: each arc's own edges (by arc id, u -> v
    first), then the chains and (imported worlds) the set-aside edges, by edge id."""
    out = []
    for aid, (fwd, rev) in sorted(edge_ids(world).items()):
        arc = world.arcs[aid]
        out += [Nav2Edge(e, (arc.u, arc.v), (aid,)) for e in fwd]
        out += [Nav2Edge(e, (arc.v, arc.u), (aid,)) for e in rev]
    out += [Nav2Edge(c.edge, c.path, c.arcs) for _, c in sorted(world.chains.items())]
    if world.site is not None:
        aliases = alias_ids(world)
        for e in sorted(world.site.set_aside, key=lambda e: e.edge):
            name = aliases.get(e.start, str(e.start))
            out.append(Nav2Edge(e.edge, (name,), (), (e.start, e.end), e.reason))
    return out


# ---------------------------------------------------------------------------------------------


def route_graph_geojson(
    world: World,
    weights: dict[int, float],
    speed_cm_s: float,
    frame: str = "map",
    overridable: bool = False,
) -> dict[str, Any]:
    """The nav2 route graph of ``world`` with edge cost = expected seconds under ``weights``.

    Arcs missing from ``weights`` get the default weight 1.0; ``speed_cm_s`` is the robot's
    nominal commanded speed; ``frame`` names the coordinates' frame.
    """
    ids = node_ids(world)
    features: list[dict[str, Any]] = []
    for name, nid in ids.items():
        n = world.nodes[name]
        features.append(
            {
                "type": "Feature",
                "properties": {
                    "id": nid,
                    "frame": frame,
                    "metadata": {"name": name, "kind": n.kind},
                },
                "geometry": {"type": "Point", "coordinates": [float(n.x), float(n.y)]},
            }
        )
    for alias, name in sorted(alias_ids(world).items()):
        n = world.nodes[name]
        features.append(
            {
                "type": "Feature",
                "properties": {
                    "id": alias,
                    "frame": frame,
                    "metadata": {"name": name, "kind": n.kind, "alias_of": ids[name]},
                },
                "geometry": {"type": "Point", "coordinates": [float(n.x), float(n.y)]},
            }
        )
    for edge in nav2_edges(world):
        features.append(_edge_feature(world, edge, ids, weights, speed_cm_s, overridable))
    return {"type": "FeatureCollection", "name": world.name, "features": features}


def _edge_feature(
    world: World,
    edge: Nav2Edge,
    ids: dict[str, int],
    weights: dict[int, float],
    speed_cm_s: float,
    overridable: bool,
) -> dict[str, Any]:
    """One edge's feature: its cost the expected seconds of the arcs along it."""
    nodes = [world.nodes[n] for n in edge.path]
    coords = [[float(n.x), float(n.y)] for n in nodes]
    if edge.ends is not None:  # set aside: no arc, no time
        start, end = edge.ends
        meta: dict[str, Any] = {"abs_time_taken": 0.0, "set_aside": edge.reason}
        return _feature(edge.id, start, end, 0.0, overridable, meta, coords * 2)
    arcs = [world.arcs[a] for a in edge.arcs]
    w = [float(weights.get(a.id, DEFAULT_WEIGHT)) for a in arcs]
    cost = sum(arc_time_s(a, wi, speed_cm_s) for a, wi in zip(arcs, w, strict=True))
    length = sum(a.length for a in arcs)
    first = arcs[0]
    meta = {
        "abs_time_taken": cost,
        "abs_speed_limit": speed_cm_s / 100.0,
        "arc": first.id,
        "direction": "forward" if (first.u, first.v) == edge.path[:2] else "reverse",
        "type": first.type,
        "corridor": first.corridor,
        "weight": w[0]
        if len(arcs) == 1
        else sum(a.length * wi for a, wi in zip(arcs, w, strict=True)) / length,
        "length_m": length,
        "speed_cm_s": speed_cm_s,
    }
    if len(arcs) > 1:
        meta["arcs"] = [a.id for a in arcs]
    start, end = ids[edge.path[0]], ids[edge.path[-1]]
    if world.site is not None:
        start, end = world.site.alias_ends.get(edge.id, (start, end))
    return _feature(edge.id, start, end, cost, overridable, meta, coords)


def _feature(
    eid: int,
    start: int,
    end: int,
    cost: float,
    overridable: bool,
    meta: dict[str, Any],
    coords: list[list[float]],
) -> dict[str, Any]:
    return {
        "type": "Feature",
        "properties": {
            "id": eid,
            "startid": start,
            "endid": end,
            "cost": cost,
            "overridable": overridable,
            "metadata": meta,
        },
        "geometry": {"type": "LineString", "coordinates": coords},
    }


def write_route_graph(path: Path, graph: dict[str, Any]) -> Path:
    """Write a route graph atomically as JSON (sorted keys: same graph -> same bytes)."""
    write_json(path, graph)
    return path


# ------------------------------------------------------------------ the scene through a day
def day_instants(day: date, tz: str, every_min: int) -> list[int]:
    """Unix UTC ns from local midnight of ``day`` in zone ``tz`` to the next local midnight
    (excluded), every ``every_min`` minutes of real time (a DST day has 23 or 25 hours)."""
    if not 0 < every_min <= 24 * 60:
        raise Nav2ExportError(f"--every {every_min}: minutes between 1 and 1440")
    start = clock.utc_ns(datetime.combine(day, datetime.min.time()), tz)
    end = clock.utc_ns(datetime.combine(day + timedelta(days=1), datetime.min.time()), tz)
    step = every_min * 60 * 1_000_000_000
    return list(range(start, end, step))


def _clock_entity(world: World, t_ns: int, label: str) -> dict[str, Any]:
    """A text entity ``clock`` above the map's top-left corner with the local time."""
    xs = [n.x for n in world.nodes.values()]
    ys = [n.y for n in world.nodes.values()]
    text = {
        "pose": foxglove.pose(float(min(xs)), float(max(ys)) + 4.0, 0.0),
        "billboard": True,
        "font_size": 18.0,
        "scale_invariant": True,
        "color": {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0},
        "text": label,
    }
    return foxglove.entity(t_ns, "clock", {"local_time": label}, texts=[text])


def scene_messages(
    world: World,
    lookup: CostLookup,
    day: date,
    every_min: int = 15,
    speed_cm_s: float = 35.0,
    goal: str | None = None,
    prior_arc: int | None = None,
) -> list[tuple[int, dict[str, Any]]]:
    """(log time ns, foxglove.SceneUpdate) of the route graph at every instant of the day.

    Each message holds the whole graph (a viewer that seeks shows the latest message alone):
    arcs coloured by the cost class of their learned weight in the local situation at that
    instant, with ``weight`` and ``cost_s`` in their metadata; the nodes; the clock.
    """
    arcs = sorted(world.arcs)
    out = []
    for t_ns in day_instants(day, world.timezone, every_min):
        when = clock.local_datetime(t_ns, world.timezone)
        w = lookup.weights(Situation(when, speed_cm_s, prior_arc, goal), arcs).weights
        costs = {a: arc_time_s(world.arcs[a], w[a], speed_cm_s) for a in arcs}
        scene = foxglove.scene_update(world, t_ns, w, costs)
        label = clock.local_iso(t_ns, world.timezone)[:16].replace("T", " ")
        scene["entities"].append(_clock_entity(world, t_ns, f"{label} {when:%a}"))
        out.append((t_ns, scene))
    return out


def scene_mcap(path: Path, world: World, messages: list[tuple[int, dict[str, Any]]]) -> Path:
    """Write scene messages as an MCAP (JSON, foxglove.SceneUpdate on SCENE_TOPIC) atomically;
    the same messages give the same bytes."""
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start(profile="", library=f"sitcost {pipeline.__version__}")
    name = "foxglove.SceneUpdate"
    sid = w.register_schema(name=name, encoding="jsonschema", data=schema_text(name))
    ch = w.register_channel(topic=SCENE_TOPIC, message_encoding="json", schema_id=sid)
    w.add_metadata("sitcost.scene", {"world": world.name, "timezone": world.timezone})
    for seq, (t_ns, msg) in enumerate(messages):
        w.add_message(ch, log_time=t_ns, data=orjson.dumps(msg), publish_time=t_ns, sequence=seq)
    w.finish()  # type: ignore[no-untyped-call]
    write_atomic(Path(path), buf.getvalue())
    return Path(path)
