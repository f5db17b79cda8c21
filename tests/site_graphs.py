"""Hand-made nav2_route graphs, one per shape nav2_route loads that a 1 m grid would not hold,
and a warehouse with all of them: GeoJSON dicts built in code."""

from __future__ import annotations

from typing import Any


def node(i: int, x: float, y: float) -> dict[str, Any]:
    return {
        "type": "Feature",
        "properties": {"id": i, "frame": "map"},
        "geometry": {"type": "Point", "coordinates": [x, y]},
    }


def edge(i: int, s: int, e: int, **props: Any) -> dict[str, Any]:
    return {
        "type": "Feature",
        "properties": {"id": i, "startid": s, "endid": e, **props},
        "geometry": {"type": "MultiLineString", "coordinates": []},
    }


def graph(
    nodes: list[tuple[int, float, float]], edges: list[tuple[int, int, int]]
) -> dict[str, Any]:
    """A FeatureCollection of the nodes (id, x, y) and edges (id, start, end), each edge's
    geometry the straight line between its nodes."""
    xy = {i: [x, y] for i, x, y in nodes}
    feats = [node(*n) for n in nodes]
    for i, s, e in edges:
        f = edge(i, s, e)
        f["geometry"]["coordinates"] = [[xy[s], xy[e]]]
        feats.append(f)
    return {"type": "FeatureCollection", "features": feats}


def two_way(first_id: int, pairs: list[tuple[int, int]]) -> list[tuple[int, int, int]]:
    """Edges both ways along each pair, ids from first_id."""
    out = []
    for k, (a, b) in enumerate(pairs):
        out += [(first_id + 2 * k, a, b), (first_id + 2 * k + 1, b, a)]
    return out


def skip_edges() -> dict[str, Any]:
    """A line 2 - 1 - 13 with the skip 2 - 13 over node 1 (both pieces edges of their own), and
    76 - 78 - 80 - 82 - 84 with a one-way skip 76 -> 80 over 78 and a two-way 80 - 84 over 82
    where 82 - 84 is no edge of its own."""
    nodes = [(2, 0.0, 0.0), (1, 0.0, 4.0), (13, 0.0, 10.0)]
    nodes += [(76, 5.0, 0.0), (78, 5.0, 3.0), (80, 5.0, 6.0), (82, 5.0, 9.0), (84, 5.0, 12.0)]
    edges = two_way(10000, [(2, 1), (1, 13), (2, 13), (76, 78), (78, 80), (80, 82)])
    edges += [(10020, 76, 80), (10021, 80, 84), (10022, 84, 80), (10023, 2, 76), (10024, 76, 2)]
    return graph(nodes, edges)


def close_nodes() -> dict[str, Any]:
    """Nodes 0.3 m and 0.6 m apart (under the POMDP's cell), two 0.5 mm apart (one place), a
    20 m edge beside them."""
    nodes = [(1, 0.0, 0.0), (2, 0.3, 0.0), (3, 0.9, 0.0), (4, 0.9005, 0.0), (5, 20.9, 0.0)]
    nodes += [(6, 0.9, 0.6)]
    edges = two_way(100, [(1, 2), (2, 3), (4, 5), (3, 6)])
    return graph(nodes, edges)


def small_angles() -> dict[str, Any]:
    """Three 20 m edges leaving node 1 at 0, 1 and 3 degrees (ends 0.35 m and 1 m apart)."""
    nodes = [(1, 0.0, 0.0), (2, 20.0, 0.0), (3, 19.997, 0.349), (4, 19.973, 1.047)]
    edges = two_way(10, [(1, 2), (1, 3), (1, 4), (2, 3)])
    return graph(nodes, edges)


def crossing() -> dict[str, Any]:
    """Two edges that cross without a node, on a square's diagonals, and its sides."""
    nodes = [(1, 0.0, 0.0), (2, 6.0, 0.0), (3, 6.0, 6.0), (4, 0.0, 6.0)]
    edges = two_way(20, [(1, 3), (2, 4), (1, 2), (2, 3), (3, 4), (4, 1)])
    return graph(nodes, edges)


def one_way_and_loop() -> dict[str, Any]:
    """A one-way triangle 1 -> 2 -> 3 -> 1, a two-way spur to 4, a self-loop on 4."""
    nodes = [(1, 0.0, 0.0), (2, 5.0, 0.0), (3, 2.5, 4.0), (4, 2.5, -3.0)]
    edges = [(30, 1, 2), (31, 2, 3), (32, 3, 1), (33, 4, 4), *two_way(34, [(1, 4)])]
    return graph(nodes, edges)


def warehouse() -> dict[str, Any]:
    """Six parallel aisles 2 m apart, 20 m long, between two cross aisles, with 0.6 m stubs to
    pick faces, collinear skip edges along the cross aisles, one-way aisles, a self-loop."""
    nodes: list[tuple[int, float, float]] = []
    edges: list[tuple[int, int, int]] = []
    for k in range(6):
        x = 2.0 * k
        south, north, mid = 10 * k + 1, 10 * k + 2, 10 * k + 3
        nodes += [(south, x, 0.0), (north, x, 20.0), (mid, x, 10.0), (10 * k + 4, x + 0.6, 10.0)]
        if k % 2:  # odd aisles one-way north
            edges += [(1000 + 10 * k, south, mid), (1001 + 10 * k, mid, north)]
        else:
            edges += two_way(1000 + 10 * k, [(south, mid), (mid, north)])
        edges += two_way(1004 + 10 * k, [(mid, 10 * k + 4)])
    for k in range(5):  # cross aisles: south and north, node to node
        edges += two_way(2000 + 10 * k, [(10 * k + 1, 10 * k + 11), (10 * k + 2, 10 * k + 12)])
    # skip edges along the south cross aisle, over one and over two nodes
    edges += two_way(3000, [(1, 21), (21, 51)])
    edges += [(3004, 2, 52), (3005, 12, 12)]
    return graph(nodes, edges)


SHAPES = {
    "skip_edges": skip_edges,
    "close_nodes": close_nodes,
    "small_angles": small_angles,
    "crossing": crossing,
    "one_way_and_loop": one_way_and_loop,
    "warehouse": warehouse,
}
