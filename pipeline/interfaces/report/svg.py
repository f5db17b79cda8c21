"""Figures as SVG: small pure functions, no plotting library, no script.

Every function returns a complete ``<svg>`` element (Markup) with a ``viewBox`` (it scales to its
container). Elements that carry text (labels, tooltips, links) come from the autoescaping
templates in ``templates/svg.xml``; the rest is geometry written here from numbers and the
module's own colours. Coordinates are written with fixed precision so that the same input gives
the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from markupsafe import Markup

from pipeline.interfaces.report.render import join, macro

# ------------------------------------------------------------------------------ cost classes
# The paper's classes relative to the default weight 1.0 (figures 14, 15, 17).
COST_CLASSES: tuple[tuple[str, float, float, str, float], ...] = (
    # name, lower bound (inclusive), upper bound (exclusive), colour, stroke width (px)
    ("about default (< 1.25)", 0.0, 1.25, "#8a96a3", 1.5),
    ("slightly more expensive (1.25-1.75)", 1.25, 1.75, "#e0b000", 3.0),
    ("somewhat more expensive (1.75-2.5)", 1.75, 2.5, "#e8731a", 5.0),
    ("much more expensive (> 2.5)", 2.5, math.inf, "#c0262d", 8.0),
)
NO_TREE = ("not in the lookup: default 1.0", "#c9d1d9", 1.5)  # an arc the lookup has no rows for
PALETTE = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
)


def num(x: float) -> str:
    """A coordinate with two decimals and no negative zero (fixed bytes for the same value)."""
    s = f"{x:.2f}"
    return "0.00" if s == "-0.00" else s


def cost_class(weight: float) -> int:
    """Index into COST_CLASSES of a learned weight."""
    for i, (_, lo, hi, _, _) in enumerate(COST_CLASSES):
        if lo <= weight < hi:
            return i
    return 0  # weights below 0 do not occur; treat them as default


def _svg(width: float, height: float, body: Sequence[str], label: str) -> Markup:
    out: Markup = macro("svg.xml", "svg")(num(width), num(height), label, _geometry(body))
    return out


def _geometry(parts: Sequence[str]) -> Markup:
    """Parts written by this module (geometry from numbers, or Markup from the templates)."""
    return Markup("".join(parts))


def _text(
    x: float, y: float, s: str, size: float = 11, anchor: str = "start", extra: str = ""
) -> Markup:
    """A text label (escaped); ``extra``: attributes written by this module."""
    out: Markup = macro("svg.xml", "text")(num(x), num(y), s, num(size), anchor, Markup(extra))
    return out


def _shape(tag: str, attrs: str, tip: str) -> Markup:
    """An element with geometry ``attrs`` (written by this module) and an escaped tooltip."""
    out: Markup = macro("svg.xml", "shape")(tag, Markup(attrs), tip)
    return out


# ------------------------------------------------------------------------------ axes
@dataclass(frozen=True)
class Axis:
    """A linear axis: data range, tick positions with labels, and a title."""

    lo: float
    hi: float
    ticks: tuple[tuple[float, str], ...]
    label: str


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About n round tick values covering [lo, hi] (steps of 1, 2 or 5 times a power of 10)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.floor(lo / step + 1e-9)
    last = math.ceil(hi / step - 1e-9)
    out = [round(k * step, 10) for k in range(first, last + 1)]
    return out


def axis(
    values: Sequence[float],
    label: str,
    include: Sequence[float] = (),
    n: int = 5,
    fmt: str = "{:g}",
) -> Axis:
    """An axis spanning values (and include), widened to round ticks."""
    vals = [v for v in (*values, *include) if math.isfinite(v)]
    lo, hi = (min(vals), max(vals)) if vals else (0.0, 1.0)
    if hi == lo:
        lo, hi = lo - 0.5, hi + 0.5
    ticks = nice_ticks(lo, hi, n)
    lo, hi = min(lo, ticks[0]), max(hi, ticks[-1])
    return Axis(lo, hi, tuple((t, fmt.format(t)) for t in ticks), label)


def hour_axis(label: str = "time of day") -> Axis:
    """0-24 h in seconds since midnight, a tick every 3 hours."""
    return Axis(0.0, 86400.0, tuple((h * 3600.0, f"{h:02d}:00") for h in range(0, 25, 3)), label)


@dataclass(frozen=True)
class _Frame:
    x: Axis
    y: Axis
    left: float
    top: float
    width: float
    height: float

    def sx(self, v: float) -> float:
        return self.left + (v - self.x.lo) / (self.x.hi - self.x.lo) * self.width

    def sy(self, v: float) -> float:
        return self.top + (1 - (v - self.y.lo) / (self.y.hi - self.y.lo)) * self.height


def _frame_parts(f: _Frame) -> list[str]:
    out = [
        f'<rect x="{num(f.left)}" y="{num(f.top)}" width="{num(f.width)}" '
        f'height="{num(f.height)}" fill="#fff" stroke="#444"/>'
    ]
    bottom = f.top + f.height
    for v, s in f.x.ticks:
        x = f.sx(v)
        out.append(
            f'<line x1="{num(x)}" y1="{num(bottom)}" x2="{num(x)}" y2="{num(bottom + 4)}" '
            'stroke="#444"/>'
        )
        out.append(_text(x, bottom + 16, s, 10, "middle"))
    for v, s in f.y.ticks:
        y = f.sy(v)
        out.append(
            f'<line x1="{num(f.left)}" y1="{num(y)}" x2="{num(f.left + f.width)}" '
            f'y2="{num(y)}" stroke="#e5e5e5"/>'
        )
        out.append(_text(f.left - 6, y + 3.5, s, 10, "end"))
    out.append(_text(f.left + f.width / 2, bottom + 32, f.x.label, 11, "middle"))
    cy = f.top + f.height / 2
    out.append(
        _text(14, cy, f.y.label, 11, "middle", f' transform="rotate(-90 {num(14)} {num(cy)})"')
    )
    return out


# ------------------------------------------------------------------------------ charts
@dataclass(frozen=True)
class Series:
    """A line (optionally with a band lo..hi per point, markers, dashes) in a line chart."""

    name: str
    points: tuple[tuple[float, float], ...]
    colour: str
    band: tuple[tuple[float, float, float], ...] = ()  # (x, lo, hi)
    dashed: bool = False
    markers: bool = False


@dataclass(frozen=True)
class Dot:
    """A scatter point with its colour and hover text."""

    x: float
    y: float
    colour: str
    title: str = ""


@dataclass(frozen=True)
class Marker:
    """A vertical line at x with a label (e.g. the chosen tree size)."""

    x: float
    label: str
    colour: str = "#555"


def _legend_parts(entries: Sequence[tuple[str, str]], x: float, y: float) -> list[str]:
    out = []
    for i, (name, colour) in enumerate(entries):
        yy = y + i * 15
        out.append(f'<rect x="{num(x)}" y="{num(yy - 8)}" width="12" height="8" fill="{colour}"/>')
        out.append(_text(x + 16, yy, name, 10))
    return out


def line_chart(
    series: Sequence[Series],
    x: Axis,
    y: Axis,
    title: str,
    *,
    dots: Sequence[Dot] = (),
    markers: Sequence[Marker] = (),
    legend: Sequence[tuple[str, str]] | None = None,
    width: float = 640,
    height: float = 320,
) -> Markup:
    """A line chart with optional bands, scatter dots and vertical markers; legend on the right."""
    entries = list(legend) if legend is not None else [(s.name, s.colour) for s in series]
    legend_w = 150 if entries else 10
    f = _Frame(x, y, 56, 26, width - 56 - legend_w, height - 26 - 42)
    out = _frame_parts(f)
    out.append(_text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    clip = "c" + _stable_id(title, width, height, legend_w)
    out.append(
        f'<clipPath id="{clip}"><rect x="{num(f.left)}" y="{num(f.top)}" '
        f'width="{num(f.width)}" height="{num(f.height)}"/></clipPath>'
    )
    body = [f'<g clip-path="url(#{clip})">']
    for s in series:
        if s.band:
            upper = [f"{num(f.sx(bx))},{num(f.sy(hi))}" for bx, _, hi in s.band]
            lower = [f"{num(f.sx(bx))},{num(f.sy(lo))}" for bx, lo, _ in reversed(s.band)]
            body.append(
                f'<polygon points="{" ".join(upper + lower)}" fill="{s.colour}" '
                'fill-opacity="0.18" stroke="none"/>'
            )
    for d in dots:
        body.append(
            _shape(
                "circle",
                f'cx="{num(f.sx(d.x))}" cy="{num(f.sy(d.y))}" r="2.2" '
                f'fill="{d.colour}" fill-opacity="0.55"',
                d.title,
            )
        )
    for s in series:
        if len(s.points) > 1:
            pts = " ".join(f"{num(f.sx(px))},{num(f.sy(py))}" for px, py in s.points)
            dash = ' stroke-dasharray="6 4"' if s.dashed else ""
            body.append(
                f'<polyline points="{pts}" fill="none" stroke="{s.colour}" stroke-width="2"{dash}/>'
            )
        if s.markers or len(s.points) == 1:
            for px, py in s.points:
                body.append(
                    _shape(
                        "circle",
                        f'cx="{num(f.sx(px))}" cy="{num(f.sy(py))}" r="3.2" fill="{s.colour}"',
                        f"{s.name}: {px:g}, {py:.3f}",
                    )
                )
    for m in markers:
        mx = f.sx(m.x)
        body.append(
            f'<line x1="{num(mx)}" y1="{num(f.top)}" x2="{num(mx)}" '
            f'y2="{num(f.top + f.height)}" stroke="{m.colour}" stroke-dasharray="3 3"/>'
        )
    body.append("</g>")
    out += body
    for m in markers:  # the label on the side of the line with more room
        mx = f.sx(m.x)
        right_half = mx > f.left + f.width / 2
        out.append(
            _text(
                mx - 3 if right_half else mx + 3,
                f.top + 12,
                m.label,
                10,
                "end" if right_half else "start",
                f' fill="{m.colour}"',
            )
        )
    out += _legend_parts(entries, f.left + f.width + 12, f.top + 10)
    return _svg(width, height, out, title)


def _stable_id(*parts: object) -> str:
    """A short id derived from the parts (the same on every run, unlike hash())."""
    import hashlib

    return hashlib.sha256(repr(parts).encode()).hexdigest()[:10]


def histogram(
    edges: Sequence[float],
    counts: Sequence[int],
    title: str,
    x_label: str,
    y_label: str = "events",
    *,
    marker: float | None = None,
    overflow_label: str | None = None,
    width: float = 640,
    height: float = 300,
) -> Markup:
    """Bars over bins [edges[i], edges[i+1]); ``marker`` draws a vertical line (e.g. 1.0)."""
    x = axis(list(edges), x_label)
    y = axis([0.0, *[float(c) for c in counts]], y_label)
    f = _Frame(x, y, 56, 26, width - 56 - 20, height - 26 - 42)
    out = _frame_parts(f)
    out.append(_text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    for i, c in enumerate(counts):
        x0, x1 = f.sx(edges[i]), f.sx(edges[i + 1])
        y0 = f.sy(float(c))
        out.append(
            _shape(
                "rect",
                f'x="{num(x0 + 0.5)}" y="{num(y0)}" width="{num(max(x1 - x0 - 1, 0.5))}" '
                f'height="{num(f.top + f.height - y0)}" fill="#4c78a8"',
                f"[{edges[i]:g}, {edges[i + 1]:g}): {c}",
            )
        )
    if marker is not None:
        mx = f.sx(marker)
        out.append(
            f'<line x1="{num(mx)}" y1="{num(f.top)}" x2="{num(mx)}" '
            f'y2="{num(f.top + f.height)}" stroke="#c0262d" stroke-dasharray="4 3"/>'
        )
        out.append(_text(mx + 3, f.top + 12, f"default {marker:g}", 10, extra=' fill="#c0262d"'))
    if overflow_label:
        out.append(_text(f.left + f.width, f.top - 4, overflow_label, 10, "end"))
    return _svg(width, height, out, title)


def bar_chart(
    labels: Sequence[str],
    values: Sequence[float],
    title: str,
    y_label: str,
    *,
    value_fmt: str = "{:.1f}",
    colours: Sequence[str] | None = None,
    width: float = 520,
    height: float = 280,
) -> Markup:
    """Vertical bars, one per label, each with its value written above it."""
    n = max(len(labels), 1)
    y = axis([0.0, *values], y_label)
    x = Axis(0.0, float(n), (), "")
    f = _Frame(x, y, 56, 26, width - 56 - 16, height - 26 - 42)
    out = _frame_parts(f)
    out.append(_text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    slot = f.width / n
    for i, (lab, v) in enumerate(zip(labels, values, strict=True)):
        colour = colours[i] if colours else PALETTE[i % len(PALETTE)]
        x0 = f.left + i * slot + slot * 0.15
        y0 = f.sy(v)
        out.append(
            f'<rect x="{num(x0)}" y="{num(y0)}" width="{num(slot * 0.7)}" '
            f'height="{num(f.top + f.height - y0)}" fill="{colour}"/>'
        )
        out.append(_text(x0 + slot * 0.35, y0 - 4, value_fmt.format(v), 10, "middle"))
        out.append(_text(x0 + slot * 0.35, f.top + f.height + 16, lab, 10, "middle"))
    return _svg(width, height, out, title)


# ------------------------------------------------------------------------------ the map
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

    out: list[str] = [_text(pad, 16, title, 12, extra=' font-weight="bold"')]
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
        line = _shape(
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
                _shape(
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
            out.append(_text(sx(x) + 3, sy(y) - 3, n, 9))
    entries = [(c[0], c[3]) for c in COST_CLASSES] + ([NO_TREE[:2]] if unlearned else [])
    entries += [(r.name, r.colour) for r in routes]
    out += _legend_parts(entries, pad, 24 + map_h + 2 * pad + 6)
    return _svg(width, height, out, title)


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


# ------------------------------------------------------------------------------ trees
DAY_NAMES = ("Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat")  # events' 0 = Sunday


def clock(seconds: float) -> str:
    """Seconds since midnight as HH:MM (rounded to the minute)."""
    m = round(seconds / 60.0)
    return f"{m // 60:02d}:{m % 60:02d}"


def _category_text(feature: str, cats: Sequence[Any], limit: int = 6) -> str:
    names = [DAY_NAMES[int(c)] if feature == "day_of_week" else str(c) for c in cats]
    shown = names if len(names) <= limit else [*names[:limit], f"... +{len(names) - limit}"]
    return "{" + ", ".join(shown) + "}"


def split_text(doc: Mapping[str, Any], node: int) -> str:
    """The condition of an internal node (true goes left), in the paper's style."""
    f = doc["nodes"]["feature"][node]
    thr = float(doc["nodes"]["threshold"][node])
    cats = doc.get("categories", {}).get(f)
    if cats is not None:
        left = [c for r, c in enumerate(cats) if r <= thr]
        return f"{f} in {_category_text(f, sorted(left, key=str))}"
    if f == "ct_s":
        return f"ct_s <= {thr:g} ({clock(thr)})"
    return f"{f} <= {thr:g}"


def tree_svg(doc: Mapping[str, Any], title: str) -> Markup:
    """A tree file (models/trees/arc-<id>.json) drawn top-down: splits, leaf weights, events."""
    nd = doc["nodes"]
    left, right = nd["left"], nd["right"]
    order: list[int] = []  # leaves in left-to-right order
    depth: dict[int, int] = {}

    def walk(n: int, d: int) -> None:
        depth[n] = d
        if left[n] < 0:
            order.append(n)
            return
        walk(left[n], d + 1)
        walk(right[n], d + 1)

    walk(0, 0)
    xpos: dict[int, float] = {leaf: float(i) for i, leaf in enumerate(order)}

    def place(n: int) -> float:
        if n not in xpos:
            xpos[n] = (place(left[n]) + place(right[n])) / 2
        return xpos[n]

    place(0)
    box_w, col_w, row_h = 150.0, 162.0, 78.0
    width = max(len(order) * col_w, 320.0) + 20
    height = (max(depth.values()) + 1) * row_h + 40

    def cx(n: int) -> float:
        return 10 + col_w / 2 + xpos[n] * col_w + (width - 20 - len(order) * col_w) / 2

    def cy(n: int) -> float:
        return 34 + depth[n] * row_h

    out: list[str] = [_text(10, 16, title, 12, extra=' font-weight="bold"')]
    for n in sorted(depth):
        if left[n] >= 0:
            for child, tag in ((left[n], "yes"), (right[n], "no")):
                out.append(
                    f'<line x1="{num(cx(n))}" y1="{num(cy(n) + 30)}" '
                    f'x2="{num(cx(child))}" y2="{num(cy(child))}" stroke="#777"/>'
                )
                mx, my = (cx(n) + cx(child)) / 2, (cy(n) + 30 + cy(child)) / 2
                out.append(_text(mx, my, tag, 9, "middle", ' fill="#555"'))
    for n in sorted(depth):
        leaf = left[n] < 0
        x0, y0 = cx(n) - box_w / 2, cy(n)
        fill = "#eef5ee" if leaf else "#eef2f8"
        _, _, _, colour, _ = COST_CLASSES[cost_class(float(nd["weight"][n]))]
        out.append(
            f'<rect x="{num(x0)}" y="{num(y0)}" width="{num(box_w)}" height="30" rx="4" '
            f'fill="{fill}" stroke="{colour if leaf else "#7a8aa0"}" '
            f'stroke-width="{2 if leaf else 1}"/>'
        )
        stats = f"w {float(nd['weight'][n]):.3f}  n {int(nd['events'][n])}"
        if leaf:
            out.append(_text(cx(n), y0 + 13, f"leaf {n}", 10, "middle", ' font-weight="bold"'))
            out.append(_text(cx(n), y0 + 25, stats, 10, "middle"))
        else:
            cond = split_text(doc, n)
            shown = cond if len(cond) <= 28 else cond[:27] + "..."
            label = _text(cx(n), y0 + 13, shown, 9.5, "middle", ' font-weight="bold"')
            stat = _text(cx(n), y0 + 25, stats, 10, "middle")
            out.append(macro("svg.xml", "group")(cond, join((label, stat))))
    return _svg(width, height, out, title)


# ------------------------------------------------------------------------------ trace viewer
BELIEVED = "#e377c2"  # the believed path: a colour no map line uses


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
    width: float = 760,
) -> Markup:
    """A trace on its map, metres with y up: map lines, the true path (solid), the believed
    path (dashed), belief clouds (a dot per pose with a heading tick, the most likely larger)."""
    xs = [p for s in segments for p in (s.x1, s.x2)] + [n[0] for n in nodes] or [0.0]
    ys = [p for s in segments for p in (s.y1, s.y2)] + [n[1] for n in nodes] or [0.0]
    span_x, span_y = max(max(xs) - min(xs), 1.0), max(max(ys) - min(ys), 1.0)
    pad = 18.0
    scale = (width - 2 * pad) / span_x
    map_h = span_y * scale
    entries = [("true path", "#222"), ("believed path", BELIEVED)]
    entries += [(c.name, c.colour) for c in clouds]
    height = 24 + map_h + 2 * pad + 15.0 * len(entries) + 10

    def sx(v: float) -> float:
        return pad + (v - min(xs)) * scale

    def sy(v: float) -> float:
        return 24 + pad + (max(ys) - v) * scale

    out: list[str] = [_text(pad, 16, title, 12, extra=' font-weight="bold"')]
    for s in segments:
        out.append(
            _shape(
                "line",
                f'x1="{num(sx(s.x1))}" y1="{num(sy(s.y1))}" x2="{num(sx(s.x2))}" '
                f'y2="{num(sy(s.y2))}" stroke="{s.colour}" stroke-width="{num(s.width)}" '
                'stroke-linecap="round"',
                s.title,
            )
        )
    for x, y, name in nodes:
        out.append(_shape("circle", f'cx="{num(sx(x))}" cy="{num(sy(y))}" r="2" fill="#555"', name))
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
            dot = _geometry(
                (
                    f'<circle cx="{num(cx)}" cy="{num(cy)}" r="{num(r)}" fill="{c.colour}" '
                    f'fill-opacity="{"0.9" if i == 0 else "0.45"}"/>'
                    f'<line x1="{num(cx)}" y1="{num(cy)}" x2="{num(tx)}" y2="{num(ty)}" '
                    f'stroke="{c.colour}" stroke-width="1.2"/>',
                )
            )
            out.append(macro("svg.xml", "group")(f"{c.name}: pose {i + 1} of {len(c.poses)}", dot))
    out += _legend_parts(entries, pad, 24 + map_h + 2 * pad + 6)
    return _svg(width, height, out, title)
