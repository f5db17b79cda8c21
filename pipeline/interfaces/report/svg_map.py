"""Maps as SVG: the topological map by learned cost class (figures 14, 15, 17) and a trace on
its map (the trace viewer)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from markupsafe import Markup

from pipeline.interfaces.report.render import macro
from pipeline.interfaces.report.svg import (
    COST_CLASSES,
    NO_TREE,
    cost_class,
    document,
    geometry,
    legend_parts,
    num,
    shape,
    text,
)


@dataclass(frozen=True)
class MapArc:
    """One arc to draw: its id, end nodes, learned weight (None: no tree), optional link."""

    id: int
    u: str
    v: str
    weight: float | None
    href: str = ""
    label: str = ""


@dataclass(frozen=True)
class Route:
    """A route drawn over the map: the arcs it takes, in order."""

    name: str
    arcs: tuple[int, ...]
    colour: str


def map_svg(
    nodes: Mapping[str, tuple[float, float]],
    arcs: Sequence[MapArc],
    title: str,
    *,
    routes: Sequence[Route] = (),
    label_nodes: Sequence[str] = (),
    width: float = 600,
) -> Markup:
    """The topological map, metres with y up: arcs coloured and thickened by cost class.

    Arcs drawn in id order; routes on top (wide translucent strokes); ``label_nodes`` named.
    """
    xs = [p[0] for p in nodes.values()] or [0.0]
    ys = [p[1] for p in nodes.values()] or [0.0]
    span_x, span_y = max(max(xs) - min(xs), 1.0), max(max(ys) - min(ys), 1.0)
    pad = 16.0
    scale = (width - 2 * pad) / span_x
    unlearned = any(a.weight is None for a in arcs)  # the legend names what the map draws
    legend_h = 15.0 * (len(COST_CLASSES) + int(unlearned) + len(routes)) + 10
    map_h = span_y * scale
    height = 24 + map_h + 2 * pad + legend_h

    def sx(v: float) -> float:
        return pad + (v - min(xs)) * scale

    def sy(v: float) -> float:
        return 24 + pad + (max(ys) - v) * scale  # y up

    out: list[str] = [text(pad, 16, title, 12, extra=' font-weight="bold"')]
    for a in sorted(arcs, key=lambda a: a.id):
        if a.u not in nodes or a.v not in nodes:
            continue
        (x1, y1), (x2, y2) = nodes[a.u], nodes[a.v]
        if a.weight is None:
            _, colour, w = NO_TREE
            dash = ' stroke-dasharray="3 3"'
            what = "not in the lookup (default 1.0)"
        else:
            _, _, _, colour, w = COST_CLASSES[cost_class(a.weight)]
            dash = ""
            what = f"weight {a.weight:.2f}"
        tip = f"arc {a.id} ({a.u}-{a.v}){' ' + a.label if a.label else ''}: {what}"
        line = shape(
            "line",
            f'x1="{num(sx(x1))}" y1="{num(sy(y1))}" x2="{num(sx(x2))}" '
            f'y2="{num(sy(y2))}" stroke="{colour}" stroke-width="{num(w)}" '
            f'stroke-linecap="round"{dash}',
            tip,
        )
        out.append(macro("svg.xml", "link")(a.href, line) if a.href else line)
    by_id = {a.id: a for a in arcs}
    for r in routes:
        pts = _route_points(r, by_id, nodes)
        if pts:
            p = " ".join(f"{num(sx(x))},{num(sy(y))}" for x, y in pts)
            out.append(
                shape(
                    "polyline",
                    f'points="{p}" fill="none" stroke="{r.colour}" '
                    'stroke-width="11" stroke-opacity="0.35" stroke-linejoin="round"',
                    r.name,
                )
            )
    for n in sorted(set(label_nodes)):
        if n in nodes:
            x, y = nodes[n]
            out.append(f'<circle cx="{num(sx(x))}" cy="{num(sy(y))}" r="2.5" fill="#222"/>')
            out.append(text(sx(x) + 3, sy(y) - 3, n, 9))
    entries = [(c[0], c[3]) for c in COST_CLASSES] + ([NO_TREE[:2]] if unlearned else [])
    entries += [(r.name, r.colour) for r in routes]
    out += legend_parts(entries, pad, 24 + map_h + 2 * pad + 6)
    return document(width, height, out, title)


def _route_points(
    r: Route, by_id: Mapping[int, MapArc], nodes: Mapping[str, tuple[float, float]]
) -> list[tuple[float, float]]:
    """Node positions along a route, following each arc from the end the previous one left."""
    pts: list[tuple[float, float]] = []
    at: str | None = None
    for i, arc_id in enumerate(r.arcs):
        a = by_id.get(arc_id)
        if a is None:
            continue
        if at is None:  # the first arc: start at the end not shared with the next arc
            nxt = by_id.get(r.arcs[i + 1]) if i + 1 < len(r.arcs) else None
            at = a.v if nxt is not None and a.v not in (nxt.u, nxt.v) else a.u
            pts.append(nodes[at])
        at = a.v if at == a.u else a.u
        pts.append(nodes[at])
    return pts


BELIEVED = "#e377c2"  # the believed path: a colour no map line uses
RECOVERED = "#d62728"  # recovered traversals: drawn translucent under the paths


@dataclass(frozen=True)
class Segment:
    """A map line in metres with its colour, stroke width (px) and hover text."""

    x1: float
    y1: float
    x2: float
    y2: float
    colour: str
    width: float
    title: str


@dataclass(frozen=True)
class Traversal:
    """A recovered traversal drawn over a trace's map: its arc's ends (metres) and hover text."""

    x1: float
    y1: float
    x2: float
    y2: float
    title: str


@dataclass(frozen=True)
class Cloud:
    """Poses (x m, y m, yaw rad) of one belief, most likely first, drawn in one colour."""

    name: str
    colour: str
    poses: tuple[tuple[float, float, float], ...]


def trace_svg(
    segments: Sequence[Segment],
    nodes: Sequence[tuple[float, float, str]],
    title: str,
    *,
    true_path: Sequence[tuple[float, float]] = (),
    believed_path: Sequence[tuple[float, float]] = (),
    clouds: Sequence[Cloud] = (),
    recovered: Sequence[Traversal] = (),
    width: float = 760,
) -> Markup:
    """A trace on its map, metres with y up: map lines, the true path (solid), the believed
    path (dashed), belief clouds (a dot per pose with a heading tick, the most likely larger) and
    the ``recovered`` traversals as wide translucent strokes along their arcs (darker where two
    overlap)."""
    xs = [p for s in segments for p in (s.x1, s.x2)] + [n[0] for n in nodes] or [0.0]
    ys = [p for s in segments for p in (s.y1, s.y2)] + [n[1] for n in nodes] or [0.0]
    span_x, span_y = max(max(xs) - min(xs), 1.0), max(max(ys) - min(ys), 1.0)
    pad = 18.0
    scale = (width - 2 * pad) / span_x
    map_h = span_y * scale
    entries = [("true path", "#222")] if true_path else []
    entries.append(("believed path", BELIEVED))
    if recovered:
        entries.append(("recovered traversals", RECOVERED))
    entries += [(c.name, c.colour) for c in clouds]
    height = 24 + map_h + 2 * pad + 15.0 * len(entries) + 10

    def sx(v: float) -> float:
        return pad + (v - min(xs)) * scale

    def sy(v: float) -> float:
        return 24 + pad + (max(ys) - v) * scale

    out: list[str] = [text(pad, 16, title, 12, extra=' font-weight="bold"')]
    for s in segments:
        out.append(
            shape(
                "line",
                f'x1="{num(sx(s.x1))}" y1="{num(sy(s.y1))}" x2="{num(sx(s.x2))}" '
                f'y2="{num(sy(s.y2))}" stroke="{s.colour}" stroke-width="{num(s.width)}" '
                'stroke-linecap="round"',
                s.title,
            )
        )
    for tr in recovered:
        out.append(
            shape(
                "line",
                f'x1="{num(sx(tr.x1))}" y1="{num(sy(tr.y1))}" x2="{num(sx(tr.x2))}" '
                f'y2="{num(sy(tr.y2))}" stroke="{RECOVERED}" stroke-width="9" '
                'stroke-opacity="0.3" stroke-linecap="round"',
                tr.title,
            )
        )
    for x, y, name in nodes:
        out.append(shape("circle", f'cx="{num(sx(x))}" cy="{num(sy(y))}" r="2" fill="#555"', name))
    for pts, colour, dash, w in (
        (true_path, "#222", "", 2.2),
        (believed_path, BELIEVED, "5 3", 1.6),
    ):
        if len(pts) > 1:
            p = " ".join(f"{num(sx(x))},{num(sy(y))}" for x, y in pts)
            d = f' stroke-dasharray="{dash}"' if dash else ""
            out.append(
                f'<polyline points="{p}" fill="none" stroke="{colour}" stroke-width="{num(w)}" '
                f'stroke-linejoin="round" stroke-opacity="0.85"{d}/>'
            )
    for c in clouds:
        for i, (x, y, yaw) in enumerate(c.poses):
            r = 4.5 if i == 0 else 3.0
            cx, cy = sx(x), sy(y)
            tx, ty = cx + 2.4 * r * math.cos(yaw), cy - 2.4 * r * math.sin(yaw)
            dot = geometry(
                (
                    f'<circle cx="{num(cx)}" cy="{num(cy)}" r="{num(r)}" fill="{c.colour}" '
                    f'fill-opacity="{"0.9" if i == 0 else "0.45"}"/>'
                    f'<line x1="{num(cx)}" y1="{num(cy)}" x2="{num(tx)}" y2="{num(ty)}" '
                    f'stroke="{c.colour}" stroke-width="1.2"/>',
                )
            )
            out.append(macro("svg.xml", "group")(f"{c.name}: pose {i + 1} of {len(c.poses)}", dot))
    out += legend_parts(entries, pad, 24 + map_h + 2 * pad + 6)
    return document(width, height, out, title)
