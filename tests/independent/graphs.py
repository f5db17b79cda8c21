"""Route graphs for the independent writer: nav2_route GeoJSON read on its own terms, and
hand-made GeoJSON graphs with the shapes real sites have (skip edges, close nodes, small
angles, crossings, long beside short edges, one-way edges, a warehouse).

Coordinates in metres (the graph's frame); an edge runs straight from its start node to its
end node (nav2_route never reads an edge's geometry).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

Feature = dict[str, Any]


def _shared_nav2() -> Path:
    """``shared/data/nav2`` beside the checkout or beside one of its parents (a worktree)."""
    here = Path(__file__).resolve().parents[2]
    for up in here.parents:
        if (up / "shared" / "data" / "nav2").is_dir():
            return up / "shared" / "data" / "nav2"
    return here.parent / "shared" / "data" / "nav2"


SHARED_NAV2 = _shared_nav2()
PUBLIC_GRAPHS = ("depot_graph", "turtlebot3_graph", "sample_graph")


@dataclass(frozen=True)
class Edge:
    id: int
    start: int
    end: int
    length_m: float
    heading: float  # rad, start -> end


@dataclass(frozen=True)
class Graph:
    """Nodes (id -> (x, y)) and directed edges, by id; zero-length and repeated edges dropped."""

    name: str
    nodes: dict[int, tuple[float, float]]
    edges: dict[int, Edge]

    def out_edges(self) -> dict[int, list[Edge]]:
        out: dict[int, list[Edge]] = {n: [] for n in self.nodes}
        for e in sorted(self.edges.values(), key=lambda e: e.id):
            out[e.start].append(e)
        return out

    def reverse_of(self, edge: Edge) -> Edge | None:
        """The lowest-id edge from ``edge.end`` to ``edge.start``, if any."""
        rev = [e for e in self.edges.values() if e.start == edge.end and e.end == edge.start]
        return min(rev, key=lambda e: e.id) if rev else None


def load(path: Path | str) -> Graph:
    """A nav2_route GeoJSON graph (Point nodes, LineString/MultiLineString edges)."""
    p = Path(path)
    data = json.loads(p.read_text())
    return from_features(p.stem, data["features"])


def from_features(name: str, features: list[Feature]) -> Graph:
    nodes: dict[int, tuple[float, float]] = {}
    for f in features:
        if f["geometry"]["type"] == "Point":
            x, y = f["geometry"]["coordinates"][:2]
            nodes[int(f["properties"]["id"])] = (float(x), float(y))
    edges: dict[int, Edge] = {}
    for f in features:
        if f["geometry"]["type"] == "Point":
            continue
        pr = f["properties"]
        eid, a, b = int(pr["id"]), int(pr["startid"]), int(pr["endid"])
        (ax, ay), (bx, by) = nodes[a], nodes[b]
        length = math.hypot(bx - ax, by - ay)
        if eid in edges or length < 1e-6:
            continue
        edges[eid] = Edge(eid, a, b, length, math.atan2(by - ay, bx - ax))
    return Graph(name, nodes, edges)


def public(name: str) -> Path:
    """A graph of ../shared/data/nav2 by stem (depot_graph, turtlebot3_graph, sample_graph)."""
    return SHARED_NAV2 / f"{name}.geojson"


# --- hand-made graphs, as GeoJSON feature collections -----------------------------------


def collection(
    name: str, nodes: dict[int, tuple[float, float]], edges: list[tuple[int, int, int]]
) -> dict[str, Any]:
    """A nav2_route GeoJSON FeatureCollection from nodes and (edge id, start, end) triples."""
    feats: list[Feature] = [
        {
            "type": "Feature",
            "properties": {"id": n, "frame": "map"},
            "geometry": {"type": "Point", "coordinates": [x, y]},
        }
        for n, (x, y) in sorted(nodes.items())
    ]
    for eid, a, b in edges:
        feats.append(
            {
                "type": "Feature",
                "properties": {"id": eid, "startid": a, "endid": b},
                "geometry": {
                    "type": "MultiLineString",
                    "coordinates": [[list(nodes[a]), list(nodes[b])]],
                },
            }
        )
    return {"type": "FeatureCollection", "name": name, "features": feats}


def _two_way(pairs: list[tuple[int, int]], first_id: int = 1000) -> list[tuple[int, int, int]]:
    out = []
    for i, (a, b) in enumerate(pairs):
        out += [(first_id + 2 * i, a, b), (first_id + 2 * i + 1, b, a)]
    return out


def collinear_skip() -> dict[str, Any]:
    """A line 0-1-2-3 with a skip edge 0-2 passing straight through node 1, and a side branch."""
    nodes = {0: (0.0, 0.0), 1: (3.0, 0.0), 2: (6.0, 0.0), 3: (9.0, 0.0), 4: (6.0, 4.0)}
    return collection("collinear_skip", nodes, _two_way([(0, 1), (1, 2), (2, 3), (0, 2), (2, 4)]))


def close_nodes() -> dict[str, Any]:
    """Two nodes 0.6 m apart inside a corridor, and a branch from each."""
    nodes = {
        0: (0.0, 0.0),
        1: (5.0, 0.0),
        2: (5.6, 0.0),
        3: (10.0, 0.0),
        4: (5.0, 4.0),
        5: (5.6, -4.0),
    }
    return collection("close_nodes", nodes, _two_way([(0, 1), (1, 2), (2, 3), (1, 4), (2, 5)]))


def small_angles() -> dict[str, Any]:
    """Three edges leaving node 0 within 15 degrees of each other."""
    nodes = {0: (0.0, 0.0), 4: (-4.0, 0.0)}
    for k, deg in enumerate((-12.0, 0.0, 12.0)):
        nodes[k + 1] = (6.0 * math.cos(math.radians(deg)), 6.0 * math.sin(math.radians(deg)))
    return collection("small_angles", nodes, _two_way([(4, 0), (0, 1), (0, 2), (0, 3), (1, 2)]))


def crossing() -> dict[str, Any]:
    """Two edges that cross without a node, in a loop of four corners."""
    nodes = {0: (0.0, 0.0), 1: (6.0, 0.0), 2: (6.0, 6.0), 3: (0.0, 6.0)}
    return collection("crossing", nodes, _two_way([(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)]))


def long_short() -> dict[str, Any]:
    """A 20 m edge beside a chain of 0.6 m edges (a rung ladder with short rungs)."""
    nodes = {
        0: (0.0, 0.0),
        1: (20.0, 0.0),
        2: (0.0, 0.6),
        3: (20.0, 0.6),
        4: (20.6, 0.6),
        5: (21.2, 0.6),
        6: (21.2, 0.0),
    }
    pairs = [(0, 1), (2, 3), (0, 2), (1, 3), (3, 4), (4, 5), (5, 6), (1, 6)]
    return collection("long_short", nodes, _two_way(pairs))


def one_way() -> dict[str, Any]:
    """A loop driven one way only, joined to a two-way spur."""
    nodes = {0: (0.0, 0.0), 1: (6.0, 0.0), 2: (6.0, 5.0), 3: (0.0, 5.0), 4: (-4.0, 0.0)}
    edges = [(2000, 0, 1), (2001, 1, 2), (2002, 2, 3), (2003, 3, 0), *_two_way([(4, 0)])]
    return collection("one_way", nodes, edges)


def warehouse(
    aisles: int = 10, aisle_len: float = 20.0, spacing: float = 2.0, per_aisle: int = 6
) -> dict[str, Any]:
    """Parallel aisles ``spacing`` m apart between two cross aisles, each aisle split into
    ``per_aisle`` edges, skip edges along some aisles (straight over one node), short 0.6 m
    stubs beside the 20 m cross links, and a dock spur; about 60-100 nodes.
    """
    nodes: dict[int, tuple[float, float]] = {}
    pairs: list[tuple[int, int]] = []

    def nid(a: int, k: int) -> int:
        return a * (per_aisle + 1) + k

    for a in range(aisles):
        for k in range(per_aisle + 1):
            nodes[nid(a, k)] = (a * spacing, k * aisle_len / per_aisle)
        pairs += [(nid(a, k), nid(a, k + 1)) for k in range(per_aisle)]
    # cross aisles at both ends and in the middle join neighbouring aisles
    for a in range(aisles - 1):
        for k in (0, per_aisle // 2, per_aisle):
            pairs.append((nid(a, k), nid(a + 1, k)))
    # skip edges: straight along an aisle over its middle node
    for a in range(0, aisles, 3):
        pairs.append((nid(a, per_aisle // 2 - 1), nid(a, per_aisle // 2 + 1)))
    base = aisles * (per_aisle + 1)
    # short stubs (0.6 m) off the south cross aisle
    for j, a in enumerate(range(1, aisles, 2)):
        x, y = nodes[nid(a, 0)]
        nodes[base + j] = (x, y - 0.6)
        pairs.append((nid(a, 0), base + j))
    # a long 20 m dock road along the west side, with a skip edge over its middle node
    d0, d1, d2 = base + 50, base + 51, base + 52
    nodes[d0], nodes[d1], nodes[d2] = (-3.0, 0.0), (-3.0, 10.0), (-3.0, 20.0)
    pairs += [(d0, d1), (d1, d2), (d0, d2), (d0, nid(0, 0)), (d2, nid(0, per_aisle))]
    return collection("warehouse", nodes, _two_way(pairs))


HAND_MADE = {
    "collinear_skip": collinear_skip,
    "close_nodes": close_nodes,
    "small_angles": small_angles,
    "crossing": crossing,
    "long_short": long_short,
    "one_way": one_way,
    "warehouse": warehouse,
}


def write(fc: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(fc, indent=1) + "\n")
    return path


def resolve(spec: str, out_dir: Path) -> Path:
    """A graph file from a path, a public graph's stem, or a hand-made graph's name (written
    to ``out_dir``)."""
    if spec in HAND_MADE:
        return write(HAND_MADE[spec](), out_dir / f"{spec}.geojson")
    if spec in PUBLIC_GRAPHS:
        return public(spec)
    return Path(spec)
