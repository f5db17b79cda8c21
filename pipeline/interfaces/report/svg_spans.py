"""Estimates with their intervals and spans over time as SVG (the planning benefit's seconds
saved, the trace viewer's timeline of recovered traversals)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from markupsafe import Markup

from pipeline.interfaces.report.svg import (
    Axis,
    Frame,
    axis,
    document,
    frame_parts,
    legend_parts,
    num,
    shape,
    text,
)


@dataclass(frozen=True)
class Estimate:
    """A value with its 95% interval (``lo``, ``hi``; None: the value alone)."""

    value: float
    lo: float | None = None
    hi: float | None = None


@dataclass(frozen=True)
class EstimateSeries:
    """One measure in an interval chart: an estimate per row label (None: not measured)."""

    name: str
    colour: str
    estimates: tuple[Estimate | None, ...]


def interval_chart(
    labels: Sequence[str],
    series: Sequence[EstimateSeries],
    title: str,
    x_label: str,
    *,
    unit: str = "",
    width: float = 760,
    row_height: float = 30,
) -> Markup:
    """Estimates with their intervals on a shared horizontal axis through 0: a row per label,
    a mark per series in each row (a dot, whiskers to the interval), the legend below."""
    vals = [
        v
        for s in series
        for e in s.estimates
        if e is not None
        for v in (e.value, e.lo, e.hi)
        if v is not None
    ]
    x = axis(vals, x_label, [0.0])
    n = max(len(labels), 1)
    left = 12 + 7 * max((len(s) for s in labels), default=4)
    plot_h = row_height * n
    f = Frame(x, Axis(0.0, float(n), (), ""), left, 26, width - left - 24, plot_h)
    out = frame_parts(f)
    out.append(text(12, 16, title, 12, extra=' font-weight="bold"'))
    zero = f.sx(0.0)
    out.append(
        f'<line x1="{num(zero)}" y1="{num(f.top)}" x2="{num(zero)}" '
        f'y2="{num(f.top + f.height)}" stroke="#444" stroke-dasharray="4 3"/>'
    )
    k = max(len(series), 1)
    for i, lab in enumerate(labels):
        y_row = f.top + i * row_height
        out.append(text(f.left - 6, y_row + row_height / 2 + 3.5, lab, 10, "end"))
        for j, s in enumerate(series):
            e = s.estimates[i] if i < len(s.estimates) else None
            if e is None:
                continue
            y = y_row + row_height * (j + 1) / (k + 1)
            tip = f"{s.name}, {lab}: {e.value:.2f}{unit}"
            if e.lo is not None and e.hi is not None:
                x0, x1 = f.sx(e.lo), f.sx(e.hi)
                tip += f" [{e.lo:.2f}, {e.hi:.2f}]"
                out.append(
                    f'<line x1="{num(x0)}" y1="{num(y)}" x2="{num(x1)}" y2="{num(y)}" '
                    f'stroke="{s.colour}" stroke-width="1.6"/>'
                )
                for xe in (x0, x1):
                    out.append(
                        f'<line x1="{num(xe)}" y1="{num(y - 3)}" x2="{num(xe)}" '
                        f'y2="{num(y + 3)}" stroke="{s.colour}" stroke-width="1.6"/>'
                    )
            out.append(
                shape(
                    "circle",
                    f'cx="{num(f.sx(e.value))}" cy="{num(y)}" r="3.4" fill="{s.colour}"',
                    tip,
                )
            )
    legend_y = f.top + f.height + 52
    out += legend_parts([(s.name, s.colour) for s in series], f.left, legend_y)
    height = legend_y + 15 * len(series) + 4
    return document(width, height, out, title)


@dataclass(frozen=True)
class Bar:
    """A time span drawn in a timeline lane, with its label and hover text."""

    lane: int
    start: float
    end: float
    label: str
    colour: str
    title: str


def timeline(
    bars: Sequence[Bar],
    x: Axis,
    title: str,
    *,
    lane_label: str = "",
    width: float = 900,
    lane_height: float = 22,
) -> Markup:
    """Spans as horizontal bars, one row per lane (lane 0 on top), labelled inside when they fit."""
    lanes = max((b.lane for b in bars), default=0) + 1
    y = Axis(0.0, float(lanes), tuple((lanes - k - 0.5, str(k)) for k in range(lanes)), lane_label)
    f = Frame(x, y, 56, 26, width - 56 - 20, lane_height * lanes)
    out = frame_parts(f)
    out.append(text(f.left, 16, title, 12, extra=' font-weight="bold"'))
    for b in bars:
        x0, x1 = f.sx(b.start), f.sx(b.end)
        top = f.top + b.lane * lane_height + 3
        out.append(
            shape(
                "rect",
                f'x="{num(x0)}" y="{num(top)}" width="{num(max(x1 - x0, 1.0))}" '
                f'height="{num(lane_height - 6)}" fill="{b.colour}" fill-opacity="0.75" '
                'stroke="#fff" stroke-width="0.5"',
                b.title,
            )
        )
        if x1 - x0 > 6.5 * len(b.label) + 4:
            out.append(text((x0 + x1) / 2, top + lane_height / 2 + 1, b.label, 9, "middle"))
    return document(width, f.top + f.height + 44, out, title)
