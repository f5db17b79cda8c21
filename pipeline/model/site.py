"""A world spec from a site's own files: a nav2_route GeoJSON route graph and, optionally, its
map-server map (YAML + PGM).

The graph is read as nav2_route's GeoJSON loader reads it: the FeatureCollection's Point
features are nodes (``properties.id``, coordinates [x, y] in metres, optional ``frame``), its
LineString and MultiLineString features are directed edges (``id``, ``startid``, ``endid``;
optional ``cost``, ``overridable``, ``metadata``, ``operations``) that run straight from the start
node to the end node (the loader never reads an edge's geometry; we only warn when it does not
start and end at its nodes); other features are ignored. Ids are unsigned integers, unique over
nodes and edges together.

What the world keeps and what it defaults:
- node name = the nav2 node id as text; ``nav2`` = that id. Nodes at the very same place (the
  depot graph has one) are one node of the lowest id, the others listed as its ``aliases``.
- an edge and its reverse (startid and endid swapped) are one two-way arc; an edge without its
  reverse is a one-way arc (no ``reverse``). Arc id = the lowest edge id, from/to = that edge's
  start/end, ``forward`` / ``reverse`` = the ids of the edges from -> to / to -> from (edges with
  the same start and end but their own ids, as in the turtlebot3 graph, share the arc and keep
  their ids). An edge listed twice with the same id on the same nodes (once aliases are merged,
  as in the depot graph) is kept once.
- arc type: ``metadata.type`` (or ``arc_type``) when it is one of world.ARC_TYPES, else "door"
  when an operation's type names a door (e.g. open_door), else "corridor".
- corridor: from the ``--extra`` file's ``corridors`` when it names the edge, else
  ``metadata.corridor``, else ``aisle <n>`` from ``metadata.aisle_number`` (or ``aisle``), else
  the straight line it lies on: arcs that go on within 20 degrees of straight through a node
  share a corridor, named ``c<lowest arc id of the line>``.
- node kind: ``metadata.kind`` when given, else "end" for a node of one neighbour, "junction".
- tasks: random legs (2 to 4) between the end nodes (every node if there are fewer than two).
- robot, noise, schedule, random obstacles: world.py's defaults, unless the extra file sets them.

The map, when given, is checked against the graph (nodes and edges in occupied or unknown cells
are reported as warnings), gives each arc what a sonar sees beside its interior cells (``left``
and ``right``: "o" open space, "w" a wall, see arc_sides), and its image, resolution, origin and
size go into the world's ``site`` section. Errors are SiteFileError, one line naming the file and the feature.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import yaml

from pipeline.core.errors import SiteFileError, WorldSpecError, YamlError
from pipeline.core.yamlsafe import read_yaml
from pipeline.model.world import ARC_TYPES, MIN_ARC_M, Node, World, arc_cells, parse_world

SAME_PLACE_M = 1e-6  # nodes at the same place to this precision are one place
UINT_MAX = 2**32 - 1  # nav2_route reads ids as C++ unsigned int
STRAIGHT_DEG = 20.0  # arcs through a node within this of straight on share a corridor
GEOMETRY_TOLERANCE_M = 0.05  # an edge geometry's ends this far from its nodes are warned about
SIDE_FROM_M, SIDE_TO_M = 0.25, 1.5  # a side is open if the map is free all this way out
EXTRA_KEYS = frozenset(
    {
        "description",
        "timezone",
        "corridors",
        "schedule",
        "random_obstacles",
        "tasks",
        "robot",
        "noise",
    }
)


@dataclass(frozen=True)
class GraphNode:
    id: int
    x: float
    y: float
    frame: str
    kind: str  # metadata.kind, "" if none
    feature: int  # index in the FeatureCollection


@dataclass(frozen=True)
class GraphEdge:
    id: int
    start: int
    end: int
    metadata: dict[str, Any]
    operation_types: tuple[str, ...]
    feature: int
    ends: tuple[tuple[float, float], tuple[float, float]] | None  # geometry's first, last point


@dataclass(frozen=True)
class RouteGraph:
    """A parsed nav2_route graph: nodes by id, directed edges in file order (duplicates kept)."""

    path: str
    nodes: dict[int, GraphNode]
    edges: list[GraphEdge]


def _where(path: str, i: int, what: str) -> str:
    return f"{path}: feature {i} ({what})"


def _uint(props: dict[str, Any], key: str, where: str) -> int:
    if key not in props:
        raise SiteFileError(f"{where}: no {key}")
    v = props[key]
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= UINT_MAX:
        raise SiteFileError(f"{where}: {key} {v!r} is not an unsigned 32-bit integer")
    return v


def _xy(v: Any, where: str) -> tuple[float, float]:
    ok = isinstance(v, list) and len(v) >= 2
    ok = ok and all(isinstance(c, int | float) and not isinstance(c, bool) for c in v[:2])
    if not ok or not all(math.isfinite(c) for c in v[:2]):
        raise SiteFileError(f"{where}: coordinates {v!r} are not [x, y] numbers")
    return float(v[0]), float(v[1])


def _line_ends(geom: dict[str, Any]) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """First and last point of a (Multi)LineString, None if they cannot be read."""
    c: Any = geom.get("coordinates")
    try:
        pts = [p for line in c for p in line] if geom["type"] == "MultiLineString" else list(c)
        first, last = pts[0], pts[-1]
        return (float(first[0]), float(first[1])), (float(last[0]), float(last[1]))
    except (TypeError, IndexError, KeyError, ValueError):
        return None


def parse_graph(text: str | bytes, path: str) -> RouteGraph:
    """Parse and check a nav2_route GeoJSON graph; ``path`` names it in errors."""
    try:
        raw = orjson.loads(text)
    except orjson.JSONDecodeError as exc:
        raise SiteFileError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(raw, dict) or raw.get("type") != "FeatureCollection":
        raise SiteFileError(f"{path}: not a GeoJSON FeatureCollection")
    features = raw.get("features")
    if not isinstance(features, list):
        raise SiteFileError(f"{path}: the FeatureCollection has no features list")
    nodes: dict[int, GraphNode] = {}
    edges: list[GraphEdge] = []
    for i, f in enumerate(features):
        geom = f.get("geometry") if isinstance(f, dict) else None
        if not isinstance(geom, dict) or not isinstance(geom.get("type"), str):
            raise SiteFileError(f"{path}: feature {i} has no geometry type")
        props = f.get("properties")
        if not isinstance(props, dict):
            raise SiteFileError(f"{path}: feature {i} ({geom['type']}) has no properties")
        kind = geom["type"]
        if kind == "Point":
            where = _where(path, i, f"node id {props.get('id')}")
            nid = _uint(props, "id", where)
            x, y = _xy(geom.get("coordinates"), where)
            if nid in nodes:
                raise SiteFileError(f"{where}: node id {nid} also at feature {nodes[nid].feature}")
            meta: Any = props.get("metadata")
            meta = meta if isinstance(meta, dict) else {}
            nodes[nid] = GraphNode(
                nid, x, y, str(props.get("frame", "map")), str(meta.get("kind", "")), i
            )
        elif kind in ("LineString", "MultiLineString"):
            where = _where(path, i, f"edge id {props.get('id')}")
            eid = _uint(props, "id", where)
            start, end = _uint(props, "startid", where), _uint(props, "endid", where)
            meta = props.get("metadata", {})
            if not isinstance(meta, dict):
                raise SiteFileError(f"{where}: metadata is not an object")
            ops = props.get("operations", {})
            pairs = (
                ops.items()
                if isinstance(ops, dict)
                else enumerate(ops if isinstance(ops, list) else [])
            )
            op_types = tuple(
                str(o.get("type", k)) if isinstance(o, dict) else str(k) for k, o in pairs
            )
            edges.append(GraphEdge(eid, start, end, meta, op_types, i, _line_ends(geom)))
    if not nodes or not edges:
        raise SiteFileError(f"{path}: the graph has no {'nodes' if not nodes else 'edges'}")
    for e in edges:
        where = _where(path, e.feature, f"edge id {e.id}")
        if e.id in nodes:
            raise SiteFileError(
                f"{where}: id {e.id} is also a node's (feature {nodes[e.id].feature})"
            )
        for key, nid in (("startid", e.start), ("endid", e.end)):
            if nid not in nodes:
                raise SiteFileError(f"{where}: {key} {nid} is not a node")
        if e.start == e.end:
            raise SiteFileError(f"{where}: a self-loop on node {e.start}")
    return RouteGraph(path, nodes, edges)


def read_graph(path: Path) -> RouteGraph:
    """Read and check a nav2_route GeoJSON graph file."""
    try:
        text = Path(path).read_bytes()
    except OSError as exc:
        raise SiteFileError(f"{path}: cannot read the graph ({exc.strerror})") from exc
    return parse_graph(text, str(path))


# ----------------------------------------------------------------------------- the map


@dataclass(frozen=True)
class SiteMap:
    """A map-server occupancy map. occ: (rows, cols) int8, 1 occupied, 0 free, -1 unknown;
    row 0 is the image's top row (the largest y)."""

    path: str
    image: str
    resolution: float  # m per cell
    origin: tuple[float, float, float]  # x, y (m), yaw (rad) of the lower-left cell's corner
    occ: np.ndarray = field(repr=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in cells."""
        return int(self.occ.shape[1]), int(self.occ.shape[0])

    def at(self, x: float, y: float) -> int:
        """Occupancy at a point in the map frame: 1, 0, -1 (unknown or off the map)."""
        ox, oy, yaw = self.origin
        dx, dy = x - ox, y - oy
        c, s = math.cos(-yaw), math.sin(-yaw)
        col = math.floor((c * dx - s * dy) / self.resolution)
        row_up = math.floor((s * dx + c * dy) / self.resolution)
        h, w = self.occ.shape
        if not (0 <= col < w and 0 <= row_up < h):
            return -1
        return int(self.occ[h - 1 - row_up, col])


def read_pgm(path: Path) -> np.ndarray:
    """A PGM image (P5 binary or P2 text) as a (rows, cols) array of values 0..maxval (uint16)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SiteFileError(f"{path}: cannot read the map image ({exc.strerror})") from exc
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' starts a comment
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise SiteFileError(f"{path}: truncated PGM header")
        tokens.append(data[start:pos])
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise SiteFileError(f"{path}: not a PGM image (magic {magic[:2]!r}); only PGM is read")
    try:
        w, h, maxval = (int(t) for t in tokens[1:])
    except ValueError as exc:
        raise SiteFileError(f"{path}: bad PGM header {tokens[1:]!r}") from exc
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise SiteFileError(f"{path}: bad PGM size {w} x {h} or maxval {maxval}")
    if magic == b"P2":
        vals = np.array(data[pos:].split()[: w * h], dtype=np.uint16)
    else:
        body = data[pos + 1 :]
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        vals = np.frombuffer(body[: w * h * dtype.itemsize], dtype=dtype).astype(np.uint16)
    if vals.size != w * h:
        raise SiteFileError(f"{path}: PGM pixels truncated ({vals.size} of {w * h})")
    if int(vals.max()) > maxval:
        raise SiteFileError(f"{path}: a PGM pixel exceeds maxval {maxval}")
    return vals.reshape(h, w)


def read_map(path: Path) -> SiteMap:
    """Read a map-server map (YAML + PGM) as nav2's map_server classifies its cells.

    p = (maxval - v) / maxval (v / maxval with ``negate: 1``); occupied if p > occupied_thresh,
    free if p < free_thresh, else unknown (modes trinary and scale alike: occupancy only).
    """
    path = Path(path)
    try:
        raw = read_yaml(path)
    except YamlError as exc:
        raise SiteFileError(str(exc)) from exc
    if not isinstance(raw, dict):
        raise SiteFileError(f"{path}: a map YAML must be a mapping")
    for key in ("image", "resolution", "origin"):
        if key not in raw:
            raise SiteFileError(f"{path}: no {key}")
    mode = str(raw.get("mode", "trinary"))
    if mode not in ("trinary", "scale"):
        raise SiteFileError(f"{path}: map mode {mode!r} not read (trinary or scale)")
    try:
        res = float(raw["resolution"])
        ox, oy, oyaw = (float(v) for v in raw["origin"])
        negate = int(raw.get("negate", 0))
        occ_t, free_t = float(raw.get("occupied_thresh", 0.65)), float(raw.get("free_thresh", 0.25))
    except (TypeError, ValueError) as exc:
        raise SiteFileError(f"{path}: bad resolution, origin or thresholds ({exc})") from exc
    if res <= 0 or negate not in (0, 1) or not 0 <= free_t <= occ_t <= 1:
        raise SiteFileError(f"{path}: resolution must be > 0, negate 0 or 1, free <= occupied")
    image = str(raw["image"])
    pix = read_pgm(path.parent / image)
    maxval = max(int(pix.max()), 1)
    if maxval <= 255:
        maxval = 255
    p = pix / maxval if negate else (maxval - pix) / maxval
    occ = np.where(p > occ_t, 1, np.where(p < free_t, 0, -1)).astype(np.int8)
    return SiteMap(str(path), image, res, (ox, oy, oyaw), occ)


def arc_sides(site_map: SiteMap, u: Node, v: Node) -> tuple[str, str]:
    """What a sonar sees left and right of each interior cell of the arc u -> v on the map:
    "o" if every point SIDE_FROM_M to SIDE_TO_M out square to the arc is free, else "w"."""
    length = math.hypot(v.x - u.x, v.y - u.y)
    nx, ny = -(v.y - u.y) / length, (v.x - u.x) / length  # unit normal to the left
    step = site_map.resolution / 2
    reach = [SIDE_FROM_M + i * step for i in range(int((SIDE_TO_M - SIDE_FROM_M) / step) + 1)]
    out = []
    for sign in (1.0, -1.0):
        out.append(
            "".join(
                "o"
                if all(site_map.at(x + sign * nx * d, y + sign * ny * d) == 0 for d in reach)
                else "w"
                for x, y in arc_cells(u, v)
            )
        )
    return out[0], out[1]


def map_warnings(graph: RouteGraph, site_map: SiteMap) -> list[str]:
    """Nodes and edges that are not in free space on the map, one line each."""
    out = []
    name = site_map.image
    for n in sorted(graph.nodes.values(), key=lambda n: n.id):
        v = site_map.at(n.x, n.y)
        if v != 0:
            what = "an occupied" if v == 1 else "an unknown (or off-map)"
            out.append(f"{graph.path}: node {n.id} lies in {what} cell of {name}")
    seen: set[tuple[int, int]] = set()
    step = site_map.resolution / 2
    for e in graph.edges:
        key = (min(e.start, e.end), max(e.start, e.end))
        if key in seen:
            continue
        seen.add(key)
        a, b = graph.nodes[e.start], graph.nodes[e.end]
        length = math.hypot(b.x - a.x, b.y - a.y)
        k = max(2, math.ceil(length / step))
        vals = [
            site_map.at(a.x + (b.x - a.x) * i / k, a.y + (b.y - a.y) * i / k) for i in range(k + 1)
        ]
        bad = sum(v == 1 for v in vals)
        if bad:
            out.append(
                f"{graph.path}: edge {e.id} ({e.start}-{e.end}) crosses "
                f"{bad * length / (k + 1):.2f} m of occupied cells of {name}"
            )
    return out


# ----------------------------------------------------------------------------- the world


@dataclass(frozen=True)
class SiteImport:
    """An imported world: its spec (YAML text), the parsed world and what was noticed."""

    text: str
    world: World
    warnings: tuple[str, ...]


def _arc_type(edges: Iterable[GraphEdge]) -> str:
    edges = list(edges)
    for e in edges:
        t = e.metadata.get("type", e.metadata.get("arc_type"))
        if isinstance(t, str) and t in ARC_TYPES:
            return t
    if any("door" in op.lower() for e in edges for op in e.operation_types):
        return "door"
    return "corridor"


def _meta_corridor(edges: Iterable[GraphEdge]) -> str:
    for e in edges:
        c = e.metadata.get("corridor")
        if isinstance(c, str) and c:
            return c
        aisle = e.metadata.get("aisle_number", e.metadata.get("aisle"))
        if isinstance(aisle, int | str) and not isinstance(aisle, bool) and str(aisle):
            return f"aisle {aisle}"
    return ""


def _lines(arcs: dict[int, tuple[int, int]], xy: dict[int, tuple[float, float]]) -> dict[int, str]:
    """Corridor name of every arc from the straight lines of the graph (see the module doc)."""
    parent = {a: a for a in arcs}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    at: dict[int, list[tuple[float, int]]] = {}
    for aid, (u, v) in arcs.items():
        for here, there in ((u, v), (v, u)):
            (x0, y0), (x1, y1) = xy[here], xy[there]
            at.setdefault(here, []).append((math.degrees(math.atan2(y1 - y0, x1 - x0)), aid))
    for node in sorted(at):
        pairs = []
        out = at[node]
        for i in range(len(out)):
            for j in range(i + 1, len(out)):
                d = abs((out[i][0] - out[j][0]) % 360.0 - 180.0)  # 0 = straight on
                if d <= STRAIGHT_DEG:
                    pairs.append((d, min(out[i][1], out[j][1]), max(out[i][1], out[j][1])))
        used: set[int] = set()
        for _, a, b in sorted(pairs):
            if a not in used and b not in used:
                used |= {a, b}
                ra, rb = find(a), find(b)
                parent[max(ra, rb)] = min(ra, rb)
    return {a: f"c{find(a)}" for a in arcs}


def _largest_part(adj: dict[int, set[int]], nodes: list[int]) -> list[int]:
    """The nodes of the largest connected part (ties: the one with the lowest id), sorted."""
    seen: set[int] = set()
    best: list[int] = []
    for start in nodes:
        if start in seen:
            continue
        part, todo = {start}, [start]
        while todo:
            for nb in adj.get(todo.pop(), ()):
                if nb not in part:
                    part.add(nb)
                    todo.append(nb)
        seen |= part
        if len(part) > len(best):
            best = sorted(part)
    return best


def _extra_corridors(raw: Any, where: str) -> dict[int, str]:
    if not isinstance(raw, dict):
        raise SiteFileError(f"{where}: corridors must map a name to a list of edge ids")
    out: dict[int, str] = {}
    for name, ids in raw.items():
        if not isinstance(ids, list) or not all(isinstance(i, int) for i in ids):
            raise SiteFileError(f"{where}: corridor {name!r} must list integer edge ids")
        for i in ids:
            out[i] = str(name)
    return out


def site_world(
    graph: RouteGraph,
    site_map: SiteMap | None = None,
    *,
    name: str | None = None,
    timezone: str | None = None,
    extra: dict[str, Any] | None = None,
    extra_origin: str = "<extra>",
) -> SiteImport:
    """The world spec of a route graph (and map): YAML text, the parsed world, warnings.

    ``extra`` (a mapping of EXTRA_KEYS) adds a description, timezone, schedule, tasks, robot,
    noise, random obstacles, and ``corridors: {name: [edge ids]}`` naming arcs by either edge.
    """
    extra = dict(extra or {})
    unknown = set(extra) - EXTRA_KEYS
    if unknown:
        raise SiteFileError(f"{extra_origin}: unknown keys {sorted(unknown)}")
    warnings: list[str] = []
    path = graph.path
    # nodes at one place are one node, of the lowest id
    canon: dict[int, int] = {}
    by_place: dict[tuple[int, int], int] = {}
    for nid in sorted(graph.nodes):
        n = graph.nodes[nid]
        place = (round(n.x / SAME_PLACE_M), round(n.y / SAME_PLACE_M))
        canon[nid] = by_place.setdefault(place, nid)
    for nid, c in sorted(canon.items()):
        if nid != c:
            warnings.append(f"{path}: node {nid} is at the place of node {c}: merged into it")
    # directed edges, once each
    directed: dict[tuple[int, int], list[GraphEdge]] = {}
    by_id: dict[int, GraphEdge] = {}
    for e in graph.edges:
        where = _where(path, e.feature, f"edge id {e.id}")
        u, v = canon[e.start], canon[e.end]
        a, b = graph.nodes[u], graph.nodes[v]
        if u == v:
            raise SiteFileError(
                f"{where}: zero length (nodes {e.start} and {e.end} are at one place)"
            )
        if math.hypot(b.x - a.x, b.y - a.y) < MIN_ARC_M:
            raise SiteFileError(f"{where}: zero length ({e.start} to {e.end})")
        if e.id in by_id:
            f = by_id[e.id]
            if (canon[f.start], canon[f.end]) != (u, v):
                raise SiteFileError(
                    f"{where}: edge id {e.id} also names another edge (feature {f.feature})"
                )
            warnings.append(
                f"{where}: edge id {e.id} listed again (feature {f.feature}) on the same nodes: kept once"
            )
            continue
        by_id[e.id] = e
        if (u, v) in directed:
            f = directed[(u, v)][0]
            warnings.append(
                f"{where}: runs from node {u} to node {v} like edge id {f.id}: one arc, both ids kept"
            )
        directed.setdefault((u, v), []).append(e)
        if e.ends is not None:
            s, t = graph.nodes[e.start], graph.nodes[e.end]
            off = max(math.dist(e.ends[0], (s.x, s.y)), math.dist(e.ends[1], (t.x, t.y)))
            if off > GEOMETRY_TOLERANCE_M:
                warnings.append(
                    f"{where}: geometry ends {off:.2f} m from its nodes (nav2 uses the nodes)"
                )
    # arcs: an edge with its reverse, or one-way
    named = _extra_corridors(extra.pop("corridors", {}) or {}, extra_origin)
    arcs: dict[int, tuple[int, int, list[GraphEdge], list[GraphEdge]]] = {}
    for (u, v), fwd in directed.items():
        rev = directed.get((v, u), [])
        if min(e.id for e in fwd) > min((e.id for e in rev), default=math.inf):
            continue
        ids = sorted(fwd, key=lambda e: e.id), sorted(rev, key=lambda e: e.id)
        arcs[ids[0][0].id] = (u, v, *ids)
    xy = {nid: (graph.nodes[nid].x, graph.nodes[nid].y) for nid in set(canon.values())}
    line = _lines({a: (u, v) for a, (u, v, _, _) in arcs.items()}, xy)
    for eid in named:
        if eid not in by_id:
            raise SiteFileError(f"{extra_origin}: corridors name edge id {eid}, not in {path}")
    degree: dict[int, set[int]] = {}
    for u, v, _, _ in arcs.values():
        degree.setdefault(u, set()).add(v)
        degree.setdefault(v, set()).add(u)
    frames = sorted({graph.nodes[n].frame for n in xy})
    if len(frames) > 1:
        warnings.append(f"{path}: nodes in several frames {frames}: taken as one")
    nodes_out = []
    for nid in sorted(xy):
        n = graph.nodes[nid]
        kind = n.kind or ("end" if len(degree.get(nid, ())) == 1 else "junction")
        row: dict[str, Any] = {"id": str(nid), "x": n.x, "y": n.y, "kind": kind, "nav2": nid}
        aliases = sorted(a for a, c in canon.items() if c == nid and a != nid)
        if aliases:
            row["aliases"] = aliases
        nodes_out.append(row)
    arcs_out = []
    for aid in sorted(arcs):
        u, v, fwd, rev = arcs[aid]
        es = fwd + rev
        corridor = next((named[e.id] for e in es if e.id in named), "") or _meta_corridor(es)
        row = {
            "id": aid,
            "from": str(u),
            "to": str(v),
            "type": _arc_type(es),
            "corridor": corridor or line[aid],
            "forward": [e.id for e in fwd],
        }
        if rev:
            row["reverse"] = [e.id for e in rev]
        if site_map is not None:
            a, b = graph.nodes[u], graph.nodes[v]
            sides = arc_sides(site_map, Node(str(u), a.x, a.y, ""), Node(str(v), b.x, b.y, ""))
            if "o" in sides[0] + sides[1]:
                row["left"], row["right"] = sides
        arcs_out.append(row)
    # default tasks: between the end nodes of the largest connected part of the graph
    part = _largest_part(degree, sorted(xy))
    if len(part) < len(xy):
        warnings.append(f"{path}: the graph is in pieces; default tasks stay in the largest one")
    ends = [str(n) for n in part if len(degree.get(n, ())) == 1]
    stops = ends if len(ends) >= 2 else [str(n) for n in part]
    world_name = name or Path(path).stem.removesuffix("_graph")
    site: dict[str, Any] = {"graph": Path(path).name, "frame": frames[0]}
    if site_map is not None:
        site["map"] = {
            "image": site_map.image,
            "resolution": site_map.resolution,
            "origin": list(site_map.origin),
            "size": list(site_map.size),
        }
        warnings.extend(map_warnings(graph, site_map))
    spec: dict[str, Any] = {
        "name": world_name,
        "description": extra.pop(
            "description", f"Imported from the nav2_route graph {Path(path).name}."
        ),
        "timezone": timezone or extra.pop("timezone", "UTC"),
        "site": site,
    }
    extra.pop("timezone", None)
    for key in ("robot", "noise"):
        if key in extra:
            spec[key] = extra.pop(key)
    spec["nodes"] = nodes_out
    spec["arcs"] = arcs_out
    spec["schedule"] = extra.pop("schedule", [])
    if "random_obstacles" in extra:
        spec["random_obstacles"] = extra.pop("random_obstacles")
    spec["tasks"] = extra.pop("tasks", {"kind": "random", "stops": stops, "legs": [2, 4]})
    inputs = [Path(path).name]
    inputs += [f"map {Path(site_map.path).name}"] if site_map else []
    inputs += [f"extra {Path(extra_origin).name}"] if extra_origin != "<extra>" else []
    text = world_text(spec, inputs)
    made_from = path if extra_origin == "<extra>" else f"{path} with {extra_origin}"
    try:
        world = parse_world(text, f"{made_from} (imported)")
    except WorldSpecError as exc:
        raise SiteFileError(str(exc)) from exc
    return SiteImport(text, world, tuple(warnings))


def _flow(v: Any) -> str:
    """One value as a single line of flow-style YAML."""
    text = str(yaml.safe_dump(v, default_flow_style=True, sort_keys=False, width=10**6))
    return text.removesuffix("\n").removesuffix("\n...").strip()


def world_text(spec: dict[str, Any], inputs: list[str]) -> str:
    """The world spec as YAML: block style at the top, one flow-style line per node, arc, rule.

    ``inputs`` names the files it was made from, for the header comment.
    """
    lines = [
        f"# {spec['name']}: a site imported from its nav2_route graph by `sitcost world import`,",
        f"# from {', '.join(inputs)}.",
        "# Regenerate rather than edit (README, 'Bring your own robot: the site').",
    ]
    for key, value in spec.items():
        if key in ("nodes", "arcs", "schedule") or (key == "tasks" and isinstance(value, dict)):
            if key == "tasks":
                lines.append(f"tasks: {_flow(value)}")
                continue
            lines.append(f"{key}:" + ("" if value else " []"))
            lines.extend(f"  - {_flow(item)}" for item in value)
        elif isinstance(value, dict):
            lines.append(f"{key}:")
            lines.extend(f"  {k}: {_flow(v)}" for k, v in value.items())
        else:
            lines.append(f"{key}: {_flow(value)}")
    return "\n".join(lines) + "\n"


def import_site(
    graph_path: Path,
    map_path: Path | None = None,
    *,
    name: str | None = None,
    timezone: str | None = None,
    extra_path: Path | None = None,
) -> SiteImport:
    """Read a site's files and make its world (see site_world)."""
    graph = read_graph(graph_path)
    site_map = read_map(map_path) if map_path is not None else None
    extra: dict[str, Any] | None = None
    if extra_path is not None:
        try:
            extra = read_yaml(extra_path) or {}
        except YamlError as exc:
            raise SiteFileError(str(exc)) from exc
        if not isinstance(extra, dict):
            raise SiteFileError(f"{extra_path}: must be a mapping")
    origin = str(extra_path) if extra_path is not None else "<extra>"
    return site_world(
        graph, site_map, name=name, timezone=timezone, extra=extra, extra_origin=origin
    )
