"""From a route graph's nodes and directed edges to the world's places and arcs.

- Nodes within MERGE_M of each other are one place, of the lowest id (the others its aliases):
  an arc shorter than that has no length to time.
- An edge whose two nodes are one place (a self-loop) is set aside: no arc, written back by the
  export with cost 0.
- An edge that passes through other nodes (within ON_LINE_M of its straight line, strictly
  between its ends; a "skip" edge) is split at each of them: it runs along the chain of arcs
  between them, and its cost is theirs summed.
- An edge and its reverse are one two-way arc, an edge without a reverse a one-way arc; edges of
  their own ids on the same two nodes share the arc. An arc's id is its lowest edge id of its own;
  an arc that only chains run along takes the lowest of their ids, else the next id above every
  id of the graph.
- What stays as it is, and is said: arcs that cross without a node, arcs leaving a node at small
  angles, arcs shorter than the POMDP's 1 m cell.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

from pipeline.core.errors import SiteFileError
from pipeline.model.site.graph import GraphEdge, RouteGraph, where

MERGE_M = 1e-3  # nodes this close are one place (world.MIN_ARC_M)
SAME_PLACE_M = 1e-6  # nodes this close are at the very same place (merged without a change)
ON_LINE_M = 0.05  # a node this close to an edge's line, between its ends, is on the edge
SMALL_ANGLE_DEG = 10.0  # arcs leaving a node closer than this in direction are reported
CELL_M = 1.0  # the POMDP's cell: shorter arcs are one step from node to node
GEOMETRY_TOLERANCE_M = 0.05  # an edge geometry's ends this far from its nodes are warned about
MAX_LISTED = 8  # a kind of note names this many cases, then counts the rest
_BUCKET_M = 1.0  # the spatial index's cell


@dataclass
class PlannedArc:
    """One arc of the world: its nodes (place ids), the edges along it each way, its own edges."""

    id: int
    u: int
    v: int
    forward: list[int]
    reverse: list[int]
    edges: list[GraphEdge]  # the edges along it, its own first (their metadata name it)


@dataclass
class Layout:
    canon: dict[int, int]  # every node id -> the id of its place
    arcs: dict[int, PlannedArc]
    chains: dict[int, list[int]]  # a split edge's id -> its path of place ids
    set_aside: list[tuple[GraphEdge, str]]
    edges: dict[int, GraphEdge]  # every edge id, once
    changes: list[str] = field(default_factory=list)  # what the import changed, recorded
    warnings: list[str] = field(default_factory=list)  # what it noticed and kept


class _Grid:
    """Points bucketed by _BUCKET_M squares, for the points near a segment."""

    def __init__(self, points: dict[int, tuple[float, float]]) -> None:
        self.points = points
        self.cells: dict[tuple[int, int], list[int]] = {}
        for key, (x, y) in points.items():
            self.cells.setdefault(self.key(x, y), []).append(key)

    @staticmethod
    def key(x: float, y: float) -> tuple[int, int]:
        return math.floor(x / _BUCKET_M), math.floor(y / _BUCKET_M)

    def near_segment(self, a: tuple[float, float], b: tuple[float, float]) -> set[int]:
        """Points in the buckets the segment a-b passes through and their neighbours."""
        n = max(1, math.ceil(2 * math.dist(a, b) / _BUCKET_M))
        keys = {
            self.key(a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n)
            for i in range(n + 1)
        }
        out: set[int] = set()
        for kx, ky in keys:
            for dx, dy in itertools.product((-1, 0, 1), repeat=2):
                out.update(self.cells.get((kx + dx, ky + dy), ()))
        return out


def _places(graph: RouteGraph, layout: Layout) -> None:
    """Nodes within MERGE_M of each other are one place, of the lowest id."""
    parent = {nid: nid for nid in graph.nodes}

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    grid: dict[tuple[int, int], list[int]] = {}
    for nid in sorted(graph.nodes):
        n = graph.nodes[nid]
        kx, ky = math.floor(n.x / MERGE_M), math.floor(n.y / MERGE_M)
        for dx, dy in itertools.product((-1, 0, 1), repeat=2):
            for other in grid.get((kx + dx, ky + dy), ()):
                o = graph.nodes[other]
                if math.hypot(n.x - o.x, n.y - o.y) <= MERGE_M:
                    ra, rb = find(nid), find(other)
                    parent[max(ra, rb)] = min(ra, rb)
        grid.setdefault((kx, ky), []).append(nid)
    for nid in sorted(graph.nodes):
        c = layout.canon[nid] = find(nid)
        if c == nid:
            continue
        n, p = graph.nodes[nid], graph.nodes[c]
        d = math.hypot(n.x - p.x, n.y - p.y)
        if d <= SAME_PLACE_M:
            layout.warnings.append(
                f"{graph.path}: node {nid} is at the place of node {c}: merged into it"
            )
        else:
            layout.changes.append(
                f"node {nid} is {d * 1000:.2f} mm from node {c}: merged into it"
                f" (an arc under {MERGE_M * 1000:g} mm has no length to time)"
            )


def _directed(graph: RouteGraph, layout: Layout) -> dict[tuple[int, int], list[GraphEdge]]:
    """Each edge once, by (start place, end place); self-loops set aside."""
    directed: dict[tuple[int, int], list[GraphEdge]] = {}
    canon, path = layout.canon, graph.path
    for e in graph.edges:
        at = where(path, e.feature, f"edge id {e.id}")
        u, v = canon[e.start], canon[e.end]
        if e.id in layout.edges:
            f = layout.edges[e.id]
            if (canon[f.start], canon[f.end]) != (u, v):
                raise SiteFileError(
                    f"{at}: edge id {e.id} also names another edge (feature {f.feature});"
                    " give each edge its own id"
                )
            layout.warnings.append(
                f"{at}: edge id {e.id} listed again (feature {f.feature}) on the same nodes: kept once"
            )
            continue
        layout.edges[e.id] = e
        if u == v:
            why = (
                "a self-loop"
                if e.start == e.end
                else f"its nodes {e.start} and {e.end} are one place"
            )
            layout.set_aside.append((e, why))
            layout.changes.append(
                f"edge {e.id} ({e.start}-{e.end}) is {why}: set aside, no arc"
                " (the export writes it back with cost 0)"
            )
            continue
        if (u, v) in directed:
            f = directed[(u, v)][0]
            layout.warnings.append(
                f"{at}: runs from node {u} to node {v} like edge id {f.id}: one arc, both ids kept"
            )
        directed.setdefault((u, v), []).append(e)
        if e.ends is not None:
            s, t = graph.nodes[e.start], graph.nodes[e.end]
            off = max(math.dist(e.ends[0], (s.x, s.y)), math.dist(e.ends[1], (t.x, t.y)))
            if off > GEOMETRY_TOLERANCE_M:
                layout.warnings.append(
                    f"{at}: geometry ends {off:.2f} m from its nodes (nav2 uses the nodes)"
                )
    return directed


def _through(u: int, v: int, xy: dict[int, tuple[float, float]], grid: _Grid) -> list[int]:
    """The places an edge u -> v passes through, in order from u."""
    (x0, y0), (x1, y1) = xy[u], xy[v]
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    on = []
    for w in grid.near_segment(xy[u], xy[v]) - {u, v}:
        dx, dy = xy[w][0] - x0, xy[w][1] - y0
        t = dx * ux + dy * uy
        if MERGE_M < t < length - MERGE_M and abs(dx * uy - dy * ux) <= ON_LINE_M:
            on.append((t, w))
    return [w for _, w in sorted(on)]


def _arc_ids(
    pieces: dict[frozenset[int], dict[tuple[int, int], list[int]]],
    own: dict[frozenset[int], list[int]],
    first_chain: dict[frozenset[int], tuple[int, int]],
    taken_ids: set[int],
) -> dict[frozenset[int], int]:
    """Each arc's id (see the module doc)."""
    ids = {pair: min(own[pair]) for pair in pieces if own.get(pair)}
    used = set(ids.values())
    spare = max(taken_ids) + 1
    for pair in sorted((p for p in pieces if p not in ids), key=lambda p: first_chain[p]):
        eid = first_chain[pair][0]
        if eid in used:
            while spare in used or spare in taken_ids:
                spare += 1
            eid = spare
        ids[pair] = eid
        used.add(eid)
    return ids


def layout(graph: RouteGraph) -> Layout:
    """The world's places and arcs from a graph (see the module doc)."""
    out = Layout(canon={}, arcs={}, chains={}, set_aside=[], edges={})
    _places(graph, out)
    directed = _directed(graph, out)
    xy = {c: (graph.nodes[c].x, graph.nodes[c].y) for c in set(out.canon.values())}
    grid = _Grid(xy)
    # every directed edge's way, and the pieces of it
    pieces: dict[frozenset[int], dict[tuple[int, int], list[int]]] = {}
    own: dict[frozenset[int], list[int]] = {}
    first_chain: dict[frozenset[int], tuple[int, int]] = {}
    for (u, v), es in sorted(directed.items(), key=lambda kv: min(e.id for e in kv[1])):
        way = [u, *_through(u, v, xy, grid), v]
        for e in es:
            if len(way) > 2:
                out.chains[e.id] = way
                out.changes.append(
                    f"edge {e.id} ({e.start}-{e.end}) passes through node"
                    f"{'s' if len(way) > 3 else ''} {', '.join(map(str, way[1:-1]))}: split into"
                    f" {len(way) - 1} arcs, its cost theirs summed (exported under id {e.id})"
                )
            for pos, (a, b) in enumerate(itertools.pairwise(way)):
                pair = frozenset((a, b))
                pieces.setdefault(pair, {}).setdefault((a, b), []).append(e.id)
                if len(way) == 2:
                    own.setdefault(pair, []).append(e.id)
                else:
                    first_chain[pair] = min(first_chain.get(pair, (e.id, pos)), (e.id, pos))
    taken = set(out.edges) | set(graph.nodes)
    ids = _arc_ids(pieces, own, first_chain, taken)
    for pair, ways in pieces.items():
        aid = ids[pair]
        lead = min(own[pair]) if own.get(pair) else first_chain[pair][0]
        u, v = next(d for d, es in ways.items() if lead in es)
        along = sorted(ways.get((u, v), [])), sorted(ways.get((v, u), []))
        mine = set(own.get(pair, []))
        order = [i for i in along[0] + along[1] if i in mine]
        order += sorted(i for i in along[0] + along[1] if i not in mine)
        out.arcs[aid] = PlannedArc(aid, u, v, *along, [out.edges[i] for i in order])
    _notes(graph, out, xy)
    return out


def _listed(items: list[str]) -> str:
    more = len(items) - MAX_LISTED
    return "; ".join(items[:MAX_LISTED]) + (f"; and {more} more" if more > 0 else "")


def _crossings(
    arcs: list[PlannedArc], xy: dict[int, tuple[float, float]]
) -> Iterator[tuple[PlannedArc, PlannedArc, float, float]]:
    """Pairs of arcs whose straight lines cross where neither has a node."""
    cells: dict[tuple[int, int], list[int]] = {}
    by_id = {a.id: a for a in arcs}
    for a in arcs:
        keys = {_Grid.key(*p) for p in _samples(xy[a.u], xy[a.v])}
        near = {(kx + dx, ky + dy) for kx, ky in keys for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
        for k in near:  # a crossing's bucket is within one of a sample of each line
            cells.setdefault(k, []).append(a.id)
    seen: set[tuple[int, int]] = set()
    for ids in cells.values():
        for i, j in itertools.combinations(sorted(set(ids)), 2):
            if (i, j) in seen:
                continue
            seen.add((i, j))
            a, b = by_id[i], by_id[j]
            if {a.u, a.v} & {b.u, b.v}:
                continue
            hit = _intersection(xy[a.u], xy[a.v], xy[b.u], xy[b.v])
            if hit is not None:
                yield a, b, *hit


def _samples(a: tuple[float, float], b: tuple[float, float]) -> Iterator[tuple[float, float]]:
    n = max(1, math.ceil(2 * math.dist(a, b) / _BUCKET_M))
    for i in range(n + 1):
        yield a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n


def _intersection(
    p: tuple[float, float], q: tuple[float, float], r: tuple[float, float], s: tuple[float, float]
) -> tuple[float, float] | None:
    """Where segments p-q and r-s cross strictly inside both, or None."""
    d1x, d1y, d2x, d2y = q[0] - p[0], q[1] - p[1], s[0] - r[0], s[1] - r[1]
    den = d1x * d2y - d1y * d2x
    if abs(den) < 1e-12:
        return None
    t = ((r[0] - p[0]) * d2y - (r[1] - p[1]) * d2x) / den
    w = ((r[0] - p[0]) * d1y - (r[1] - p[1]) * d1x) / den
    if 0 < t < 1 and 0 < w < 1:
        return p[0] + t * d1x, p[1] + t * d1y
    return None


def _notes(graph: RouteGraph, out: Layout, xy: dict[int, tuple[float, float]]) -> None:
    """What stays as it is, and is said (see the module doc)."""
    arcs = [out.arcs[a] for a in sorted(out.arcs)]
    path = graph.path
    crossing = [
        f"arcs {a.id} ({a.u}-{a.v}) and {b.id} ({b.u}-{b.v}) at ({x:.2f}, {y:.2f})"
        for a, b, x, y in _crossings(arcs, xy)
    ]
    if crossing:
        out.warnings.append(
            f"{path}: {len(crossing)} crossings without a node, kept apart (nav2_route cannot"
            f" turn there either): {_listed(crossing)}"
        )
    leaving: dict[int, list[tuple[float, int]]] = {}
    for a in arcs:
        for here, there in ((a.u, a.v), (a.v, a.u)):
            (x0, y0), (x1, y1) = xy[here], xy[there]
            leaving.setdefault(here, []).append((math.degrees(math.atan2(y1 - y0, x1 - x0)), a.id))
    close = []
    for nid in sorted(leaving):
        for (d1, a1), (d2, a2) in itertools.combinations(sorted(leaving[nid]), 2):
            gap = min(abs(d1 - d2), 360.0 - abs(d1 - d2))
            if gap < SMALL_ANGLE_DEG:
                close.append(f"{a1} and {a2} at node {nid} ({gap:.1f} deg)")
    if close:
        out.warnings.append(
            f"{path}: {len(close)} pairs of arcs leave a node less than {SMALL_ANGLE_DEG:g} degrees"
            f" apart, kept, each its own heading: {_listed(close)}"
        )
    short = [(math.dist(xy[a.u], xy[a.v]), a.id) for a in arcs]
    short = sorted(s for s in short if s[0] < CELL_M)
    if short:
        out.warnings.append(
            f"{path}: {len(short)} arcs shorter than the POMDP's {CELL_M:g} m cell"
            f" ({short[0][0]:.2f} m to {short[-1][0]:.2f} m), each one step from node to node:"
            f" {_listed([f'arc {i} {d:.2f} m' for d, i in short])}"
        )
