"""A nav2_route GeoJSON route graph, read as nav2_route's GeoJSON loader reads it.

The FeatureCollection's Point features are nodes (``properties.id``, coordinates [x, y] in
metres, optional ``frame``), its LineString and MultiLineString features directed edges (``id``,
``startid``, ``endid``; optional ``cost``, ``overridable``, ``metadata``, ``operations``) that run
straight from the start node to the end node (the loader never reads an edge's geometry); other
features are ignored. Ids are unsigned 32-bit integers. What the loader itself would fail on (a
missing id, an edge to a node that does not exist) is refused here too; what it takes silently
but cannot route on consistently (two nodes or two edges of one id, an edge id that is also a
node's) is refused with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson

from pipeline.core.errors import SiteFileError
from pipeline.model.site.limits import MAX_COORD_M, ImportLimits, read_bounded

UINT_MAX = 2**32 - 1  # nav2_route reads ids as C++ unsigned int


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


def where(path: str, i: int, what: str) -> str:
    """How an error names a feature: the file, its index and what it is."""
    return f"{path}: feature {i} ({what})"


def _uint(props: dict[str, Any], key: str, at: str) -> int:
    if key not in props:
        raise SiteFileError(f"{at}: no {key}")
    v = props[key]
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= UINT_MAX:
        raise SiteFileError(f"{at}: {key} {_short(v)} is not an unsigned 32-bit integer")
    return v


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _xy(v: Any, at: str) -> tuple[float, float]:
    ok = isinstance(v, list) and len(v) >= 2
    ok = ok and all(isinstance(c, int | float) and not isinstance(c, bool) for c in v[:2])
    if not ok or not all(math.isfinite(c) for c in v[:2]):
        raise SiteFileError(f"{at}: coordinates {_short(v)} are not [x, y] numbers")
    x, y = float(v[0]), float(v[1])
    if max(abs(x), abs(y)) > MAX_COORD_M:
        raise SiteFileError(
            f"{at}: coordinates [{x:.6g}, {y:.6g}] are beyond +-{MAX_COORD_M:.0e} m of the origin"
        )
    return x, y


def _line_ends(geom: dict[str, Any]) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """First and last point of a (Multi)LineString, None if they cannot be read."""
    c: Any = geom.get("coordinates")
    try:
        if geom["type"] == "MultiLineString":
            first, last = c[0][0], c[-1][-1]
        else:
            first, last = c[0], c[-1]
        return (float(first[0]), float(first[1])), (float(last[0]), float(last[1]))
    except (TypeError, IndexError, KeyError, ValueError):
        return None


def _operation_types(ops: Any) -> tuple[str, ...]:
    pairs = (
        ops.items() if isinstance(ops, dict) else enumerate(ops if isinstance(ops, list) else [])
    )
    return tuple(str(o.get("type", k)) if isinstance(o, dict) else str(k) for k, o in pairs)


def parse_graph(text: str | bytes, path: str) -> RouteGraph:
    """Parse and check a nav2_route GeoJSON graph; ``path`` names it in errors."""
    try:
        raw = orjson.loads(text)
    except orjson.JSONDecodeError as exc:
        raise SiteFileError(f"{path}: not valid JSON ({str(exc)[:120]})") from exc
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
        kind = geom["type"]
        if kind not in ("Point", "LineString", "MultiLineString"):
            continue  # nav2_route skips other geometries too
        if not isinstance(props, dict):
            raise SiteFileError(f"{path}: feature {i} ({_short(kind)}) has no properties")
        if kind == "Point":
            at = where(path, i, f"node id {_short(props.get('id'))}")
            nid = _uint(props, "id", at)
            x, y = _xy(geom.get("coordinates"), at)
            if nid in nodes:
                raise SiteFileError(
                    f"{at}: node id {nid} also at feature {nodes[nid].feature}"
                    " (nav2_route would route from the last one only): give each node its own id"
                )
            meta: Any = props.get("metadata")
            meta = meta if isinstance(meta, dict) else {}
            nodes[nid] = GraphNode(
                nid, x, y, str(props.get("frame", "map")), str(meta.get("kind", "")), i
            )
        else:
            at = where(path, i, f"edge id {_short(props.get('id'))}")
            eid = _uint(props, "id", at)
            start, end = _uint(props, "startid", at), _uint(props, "endid", at)
            meta = props.get("metadata", {})
            if not isinstance(meta, dict):
                raise SiteFileError(f"{at}: metadata is not an object")
            ops = _operation_types(props.get("operations", {}))
            edges.append(GraphEdge(eid, start, end, meta, ops, i, _line_ends(geom)))
    if not nodes or not edges:
        raise SiteFileError(f"{path}: the graph has no {'nodes' if not nodes else 'edges'}")
    for e in edges:
        at = where(path, e.feature, f"edge id {e.id}")
        if e.id in nodes:
            raise SiteFileError(
                f"{at}: id {e.id} is also a node's (feature {nodes[e.id].feature});"
                " nav2_route asks for ids unique over nodes and edges: renumber one"
            )
        for key, nid in (("startid", e.start), ("endid", e.end)):
            if nid not in nodes:
                raise SiteFileError(f"{at}: {key} {nid} is not a node")
    return RouteGraph(path, nodes, edges)


def read_graph(path: Path, limits: ImportLimits | None = None) -> RouteGraph:
    """Read and check a nav2_route GeoJSON graph file (its size checked before it is read)."""
    text = read_bounded(path, "graph file", "max_graph_bytes", limits or ImportLimits())
    return parse_graph(text, str(path))
