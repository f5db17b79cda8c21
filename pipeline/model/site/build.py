"""The world spec of a site: its route graph's layout (shapes.py), named and described.

What the world keeps and what it defaults:
- node name = the nav2 node id as text; ``nav2`` = that id; ``aliases`` = the ids merged into it.
- arc: ``forward`` / ``reverse`` = the ids of the edges along it from -> to / to -> from (a split
  edge is listed on every arc of its way, and its way is in ``chains``); a self-loop is in
  ``site.set_aside``; an edge from or to an alias has its own ends in ``site.alias_ends``; what
  the import changed is in ``site.changes``.
- arc type: ``metadata.type`` (or ``arc_type``) when it is one of world.ARC_TYPES, else "door"
  when an operation's type names a door (e.g. open_door), else "corridor".
- corridor: from the ``--extra`` file's ``corridors`` when it names an edge along the arc, else
  ``metadata.corridor``, else ``aisle <n>`` from ``metadata.aisle_number`` (or ``aisle``), else
  the straight line it lies on: arcs that go on within 20 degrees of straight through a node
  share a corridor, named ``c<lowest arc id of the line>``.
- node kind: ``metadata.kind`` when given, else "end" for a node of one neighbour, "junction".
- tasks: random legs (2 to 4) between the end nodes (every node if there are fewer than two).
- robot, noise, schedule, random obstacles: world.py's defaults, unless the extra file sets them.
- the map, when given: warnings for nodes and edges off free space, each arc's sides (mapfile).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from pipeline.core.errors import SiteFileError, WorldSpecError
from pipeline.model.site.graph import GraphEdge, RouteGraph, read_graph
from pipeline.model.site.limits import ImportLimits, load_yaml, too_large
from pipeline.model.site.mapfile import SiteMap, arc_sides, map_warnings, read_map
from pipeline.model.site.shapes import Layout, layout
from pipeline.model.world import ARC_TYPES, Node, World, parse_world, segments

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml's emitter, same text
STRAIGHT_DEG = 20.0  # arcs through a node within this of straight on share a corridor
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
        "limits",
    }
)


@dataclass(frozen=True)
class SiteImport:
    """An imported world: its spec (YAML text), the parsed world, what the import changed in the
    graph (also in the spec's site.changes) and what it noticed (``warnings``, the changes among
    them)."""

    text: str
    world: World
    warnings: tuple[str, ...]
    changes: tuple[str, ...] = ()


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


def check_size(graph: RouteGraph, limits: ImportLimits) -> None:
    """The site's extent and its POMDP cells (about one per metre of arc) within the limits,
    from the node coordinates alone: before anything of its size is allocated."""
    xs = [n.x for n in graph.nodes.values()]
    ys = [n.y for n in graph.nodes.values()]
    extent = max(max(xs) - min(xs), max(ys) - min(ys))
    if extent > limits.max_extent_m:
        fact = f"the nodes span {extent:.6g} m"
        raise too_large(graph.path, fact, "max_extent_m", limits.max_extent_m)
    pairs = {(min(e.start, e.end), max(e.start, e.end)) for e in graph.edges}
    cells = len(graph.nodes)
    for a, b in sorted(pairs):
        na, nb = graph.nodes[a], graph.nodes[b]
        cells += segments(math.hypot(nb.x - na.x, nb.y - na.y)) - 1
        if cells > limits.max_cells:
            fact = f"its arcs need more than {limits.max_cells} POMDP cells (about one per metre)"
            raise too_large(graph.path, fact, "max_cells", limits.max_cells)


def _nodes_out(graph: RouteGraph, lay: Layout, degree: dict[int, set[int]]) -> list[dict[str, Any]]:
    merged: dict[int, list[int]] = {}
    for a, c in sorted(lay.canon.items()):
        if a != c:
            merged.setdefault(c, []).append(a)
    out = []
    for nid in sorted(set(lay.canon.values())):
        n = graph.nodes[nid]
        kind = n.kind or ("end" if len(degree.get(nid, ())) == 1 else "junction")
        row: dict[str, Any] = {"id": str(nid), "x": n.x, "y": n.y, "kind": kind, "nav2": nid}
        aliases = merged.get(nid, [])
        if aliases:
            row["aliases"] = aliases
        out.append(row)
    return out


def _arcs_out(
    graph: RouteGraph, lay: Layout, named: dict[int, str], site_map: SiteMap | None
) -> list[dict[str, Any]]:
    xy = {nid: (graph.nodes[nid].x, graph.nodes[nid].y) for nid in set(lay.canon.values())}
    line = _lines({a.id: (a.u, a.v) for a in lay.arcs.values()}, xy)
    out = []
    for aid in sorted(lay.arcs):
        arc = lay.arcs[aid]
        es = arc.edges
        corridor = next((named[e.id] for e in es if e.id in named), "") or _meta_corridor(es)
        row: dict[str, Any] = {
            "id": aid,
            "from": str(arc.u),
            "to": str(arc.v),
            "type": _arc_type(es),
            "corridor": corridor or line[aid],
            "forward": arc.forward,
        }
        if arc.reverse:
            row["reverse"] = arc.reverse
        if site_map is not None:
            a, b = graph.nodes[arc.u], graph.nodes[arc.v]
            sides = arc_sides(
                site_map, Node(str(arc.u), a.x, a.y, ""), Node(str(arc.v), b.x, b.y, "")
            )
            if "o" in sides[0] + sides[1]:
                row["left"], row["right"] = sides
        out.append(row)
    return out


def _site_section(
    graph: RouteGraph, lay: Layout, site_map: SiteMap | None, limits: ImportLimits, frame: str
) -> dict[str, Any]:
    site: dict[str, Any] = {"graph": Path(graph.path).name, "frame": frame}
    if site_map is not None:
        site["map"] = {
            "image": site_map.image,
            "resolution": site_map.resolution,
            "origin": list(site_map.origin),
            "size": list(site_map.size),
        }
    set_aside = {e.id for e, _ in lay.set_aside}
    moved = [
        {"edge": e.id, "from": e.start, "to": e.end}
        for eid, e in sorted(lay.edges.items())
        if eid not in set_aside and (lay.canon[e.start], lay.canon[e.end]) != (e.start, e.end)
    ]
    if moved:  # edges of a node merged into another: the export gives them back their own
        site["alias_ends"] = moved
    if lay.set_aside:
        site["set_aside"] = [
            {"edge": e.id, "from": e.start, "to": e.end, "reason": why} for e, why in lay.set_aside
        ]
    if lay.changes:
        site["changes"] = lay.changes
    if "max_cells" in limits.changed():
        site["limits"] = {"max_cells": limits.max_cells}
    return site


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
    noise, random obstacles, ``corridors: {name: [edge ids]}`` naming arcs by an edge along them,
    and ``limits`` (see limits.ImportLimits).
    """
    extra = dict(extra or {})
    unknown = set(extra) - EXTRA_KEYS
    if unknown:
        raise SiteFileError(f"{extra_origin}: unknown keys {sorted(unknown)}")
    limits = ImportLimits.from_extra(extra.pop("limits", None), extra_origin)
    check_size(graph, limits)
    path = graph.path
    lay = layout(graph)
    warnings = list(lay.warnings) + [f"{path}: changed: {c}" for c in lay.changes]
    named = _extra_corridors(extra.pop("corridors", {}) or {}, extra_origin)
    for eid in named:
        if eid not in lay.edges:
            raise SiteFileError(f"{extra_origin}: corridors name edge id {eid}, not in {path}")
    degree: dict[int, set[int]] = {}
    for arc in lay.arcs.values():
        degree.setdefault(arc.u, set()).add(arc.v)
        degree.setdefault(arc.v, set()).add(arc.u)
    places = sorted(set(lay.canon.values()))
    frames = sorted({graph.nodes[n].frame for n in places})
    if len(frames) > 1:
        warnings.append(f"{path}: nodes in several frames {frames}: taken as one")
    # default tasks: between the end nodes of the largest connected part of the graph
    part = _largest_part(degree, places)
    if len(part) < len(places):
        warnings.append(f"{path}: the graph is in pieces; default tasks stay in the largest one")
    ends = [str(n) for n in part if len(degree.get(n, ())) == 1]
    stops = ends if len(ends) >= 2 else [str(n) for n in part]
    if site_map is not None:
        warnings.extend(map_warnings(graph, site_map))
    spec: dict[str, Any] = {
        "name": name or Path(path).stem.removesuffix("_graph"),
        "description": extra.pop(
            "description", f"Imported from the nav2_route graph {Path(path).name}."
        ),
        "timezone": timezone or extra.pop("timezone", "UTC"),
        "site": _site_section(graph, lay, site_map, limits, frames[0]),
    }
    extra.pop("timezone", None)
    for key in ("robot", "noise"):
        if key in extra:
            spec[key] = extra.pop(key)
    spec["nodes"] = _nodes_out(graph, lay, degree)
    spec["arcs"] = _arcs_out(graph, lay, named, site_map)
    if lay.chains:
        spec["chains"] = [
            {"edge": eid, "path": [str(n) for n in way]} for eid, way in sorted(lay.chains.items())
        ]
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
    return SiteImport(text, world, tuple(warnings), tuple(lay.changes))


def _flow(v: Any) -> str:
    """One value as a single line of flow-style YAML."""
    text = str(yaml.dump(v, Dumper=_DUMPER, default_flow_style=True, sort_keys=False, width=10**6))
    return text.removesuffix("\n").removesuffix("\n...").strip()


def world_text(spec: dict[str, Any], inputs: list[str]) -> str:
    """The world spec as YAML: block style at the top, one flow-style line per node, arc, rule,
    chain and change.

    ``inputs`` names the files it was made from, for the header comment.
    """
    lines = [
        f"# {spec['name']}: a site imported from its nav2_route graph by `sitcost world import`,",
        f"# from {', '.join(inputs)}.",
        "# Regenerate rather than edit (README, 'Bring your own robot: the site').",
    ]
    for key, value in spec.items():
        if key in ("nodes", "arcs", "schedule", "chains") or (
            key == "tasks" and isinstance(value, dict)
        ):
            if key == "tasks":
                lines.append(f"tasks: {_flow(value)}")
                continue
            lines.append(f"{key}:" + ("" if value else " []"))
            lines.extend(f"  - {_flow(item)}" for item in value)
        elif isinstance(value, dict):
            lines.append(f"{key}:")
            for k, v in value.items():
                if isinstance(v, list) and k in ("alias_ends", "set_aside", "changes"):
                    lines.append(f"  {k}:")
                    lines.extend(f"    - {_flow(item)}" for item in v)
                else:
                    lines.append(f"  {k}: {_flow(v)}")
        else:
            lines.append(f"{key}: {_flow(value)}")
    return "\n".join(lines) + "\n"


def _read_extra(extra_path: Path) -> dict[str, Any]:
    extra = load_yaml(Path(extra_path), "extra") or {}
    if not isinstance(extra, dict):
        raise SiteFileError(f"{extra_path}: must be a mapping")
    return extra


def import_site(
    graph_path: Path,
    map_path: Path | None = None,
    *,
    name: str | None = None,
    timezone: str | None = None,
    extra_path: Path | None = None,
) -> SiteImport:
    """Read a site's files and make its world (see site_world); the extra file first, as its
    ``limits`` bound what the others may be."""
    extra = _read_extra(extra_path) if extra_path is not None else None
    origin = str(extra_path) if extra_path is not None else "<extra>"
    limits = ImportLimits.from_extra((extra or {}).get("limits"), origin)
    graph = read_graph(graph_path, limits)
    site_map = read_map(map_path, limits) if map_path is not None else None
    return site_world(
        graph, site_map, name=name, timezone=timezone, extra=extra, extra_origin=origin
    )
