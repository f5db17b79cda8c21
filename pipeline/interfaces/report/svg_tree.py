"""A regression tree as SVG (figure 11): splits top-down, leaf weights and events."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from markupsafe import Markup

from pipeline.interfaces.report.render import join, macro
from pipeline.interfaces.report.svg import (
    COST_CLASSES,
    clock,
    cost_class,
    document,
    num,
    text,
)

_DAY_NAMES = ("Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat")  # events' 0 = Sunday


def _category_text(feature: str, cats: Sequence[Any], limit: int = 6) -> str:
    names = [_DAY_NAMES[int(c)] if feature == "day_of_week" else str(c) for c in cats]
    shown = names if len(names) <= limit else [*names[:limit], f"... +{len(names) - limit}"]
    return "{" + ", ".join(shown) + "}"


def _split_text(doc: Mapping[str, Any], node: int) -> str:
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

    out: list[str] = [text(10, 16, title, 12, extra=' font-weight="bold"')]
    for n in sorted(depth):
        if left[n] >= 0:
            for child, tag in ((left[n], "yes"), (right[n], "no")):
                out.append(
                    f'<line x1="{num(cx(n))}" y1="{num(cy(n) + 30)}" '
                    f'x2="{num(cx(child))}" y2="{num(cy(child))}" stroke="#777"/>'
                )
                mx, my = (cx(n) + cx(child)) / 2, (cy(n) + 30 + cy(child)) / 2
                out.append(text(mx, my, tag, 9, "middle", ' fill="#555"'))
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
            out.append(text(cx(n), y0 + 13, f"leaf {n}", 10, "middle", ' font-weight="bold"'))
            out.append(text(cx(n), y0 + 25, stats, 10, "middle"))
        else:
            cond = _split_text(doc, n)
            shown = cond if len(cond) <= 28 else cond[:27] + "..."
            label = text(cx(n), y0 + 13, shown, 9.5, "middle", ' font-weight="bold"')
            stat = text(cx(n), y0 + 25, stats, 10, "middle")
            out.append(macro("svg.xml", "group")(cond, join((label, stat))))
    return document(width, height, out, title)
