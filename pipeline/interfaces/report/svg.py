"""Figures as SVG: small pure functions, no plotting library, no script. This module holds the
primitives, axes and charts (and the paper's cost classes); maps are in ``svg_map``, trees in
``svg_tree``, estimates with their intervals and spans over time in ``svg_spans``.

Every function returns a complete ``<svg>`` element (Markup) with a ``viewBox`` (it scales to its
container). Elements that carry text (labels, tooltips, links) come from the autoescaping
templates in ``templates/svg.xml``; the rest is geometry written here from numbers and the
module's own colours. Coordinates are written with fixed precision so that the same input gives
the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from markupsafe import Markup

from pipeline.interfaces.report.render import macro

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


def document(width: float, height: float, body: Sequence[str], label: str) -> Markup:
    out: Markup = macro("svg.xml", "svg")(num(width), num(height), label, geometry(body))
    return out


def geometry(parts: Sequence[str]) -> Markup:
    """Parts written by this module (geometry from numbers, or Markup from the templates)."""
    return Markup("".join(parts))


def text(
    x: float, y: float, s: str, size: float = 11, anchor: str = "start", extra: str = ""
) -> Markup:
    """A text label (escaped); ``extra``: attributes written by this module."""
    out: Markup = macro("svg.xml", "text")(num(x), num(y), s, num(size), anchor, Markup(extra))
    return out


def shape(tag: str, attrs: str, tip: str) -> Markup:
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
class Frame:
    """A plot area: its axes and its box on the canvas (px)."""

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


def frame_parts(f: Frame) -> list[str]:
    """The box, ticks, grid lines and axis labels of a plot area."""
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
        out.append(text(x, bottom + 16, s, 10, "middle"))
    for v, s in f.y.ticks:
        y = f.sy(v)
        out.append(
            f'<line x1="{num(f.left)}" y1="{num(y)}" x2="{num(f.left + f.width)}" '
            f'y2="{num(y)}" stroke="#e5e5e5"/>'
        )
        out.append(text(f.left - 6, y + 3.5, s, 10, "end"))
    out.append(text(f.left + f.width / 2, bottom + 32, f.x.label, 11, "middle"))
    cy = f.top + f.height / 2
    out.append(
        text(14, cy, f.y.label, 11, "middle", f' transform="rotate(-90 {num(14)} {num(cy)})"')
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


def legend_parts(entries: Sequence[tuple[str, str]], x: float, y: float) -> list[str]:
    out = []
    for i, (name, colour) in enumerate(entries):
        yy = y + i * 15
        out.append(f'<rect x="{num(x)}" y="{num(yy - 8)}" width="12" height="8" fill="{colour}"/>')
        out.append(text(x + 16, yy, name, 10))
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
    f = Frame(x, y, 56, 26, width - 56 - legend_w, height - 26 - 42)
    out = frame_parts(f)
    out.append(text(f.left, 16, title, 12, extra=' font-weight="bold"'))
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
            shape(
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
                    shape(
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
            text(
                mx - 3 if right_half else mx + 3,
                f.top + 12,
                m.label,
                10,
                "end" if right_half else "start",
                f' fill="{m.colour}"',
            )
        )
    out += legend_parts(entries, f.left + f.width + 12, f.top + 10)
    return document(width, height, out, title)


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
    f = Frame(x, y, 56, 26, width - 56 - 20, height - 26 - 42)
    out = frame_parts(f)
    out.append(text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    for i, c in enumerate(counts):
        x0, x1 = f.sx(edges[i]), f.sx(edges[i + 1])
        y0 = f.sy(float(c))
        out.append(
            shape(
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
        out.append(text(mx + 3, f.top + 12, f"default {marker:g}", 10, extra=' fill="#c0262d"'))
    if overflow_label:
        out.append(text(f.left + f.width, f.top - 4, overflow_label, 10, "end"))
    return document(width, height, out, title)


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
    f = Frame(x, y, 56, 26, width - 56 - 16, height - 26 - 42)
    out = frame_parts(f)
    out.append(text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    slot = f.width / n
    for i, (lab, v) in enumerate(zip(labels, values, strict=True)):
        colour = colours[i] if colours else PALETTE[i % len(PALETTE)]
        x0 = f.left + i * slot + slot * 0.15
        y0 = f.sy(v)
        out.append(
            f'<rect x="{num(x0)}" y="{num(y0)}" width="{num(slot * 0.7)}" '
            f'height="{num(f.top + f.height - y0)}" fill="{colour}"/>'
        )
        out.append(text(x0 + slot * 0.35, y0 - 4, value_fmt.format(v), 10, "middle"))
        out.append(text(x0 + slot * 0.35, f.top + f.height + 16, lab, 10, "middle"))
    return document(width, height, out, title)


def clock(seconds: float) -> str:
    """Seconds since midnight as HH:MM (rounded to the minute)."""
    m = round(seconds / 60.0)
    return f"{m // 60:02d}:{m % 60:02d}"
