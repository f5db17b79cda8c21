"""HTML pages from Jinja2 templates (``templates/``, autoescaped): one inlined CSS block, no script.

Only this module and ``svg`` produce markup. Every macro and template escapes what it is given
unless it is already :class:`markupsafe.Markup` (what the macros return), so text from data (node
ids, goals, file names, reject reasons, JSON values) cannot inject markup. Figures arrive as
Markup from ``svg``, whose templates escaped their own labels. Pieces are joined with
:func:`join`, which escapes plain strings too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from functools import cache
from typing import Any

import jinja2
from markupsafe import Markup

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;
background:#fafafa;line-height:1.45}
header{background:#263238;color:#fff;padding:.6rem 1.2rem}
header a{color:#cfe3ff;margin-right:1rem;text-decoration:none;font-size:.92rem}
header a:hover{text-decoration:underline}
header .title{font-weight:bold;color:#fff;margin-right:1.5rem}
main{max-width:1240px;margin:0 auto;padding:1rem 1.2rem 3rem}
h1{font-size:1.45rem;margin:.4rem 0 .8rem}h2{font-size:1.15rem;margin:1.6rem 0 .5rem}
p.note{color:#555;font-size:.92rem;max-width:60rem}
.missing{background:#fff4e5;border:1px solid #f0c36d;padding:.5rem .8rem;border-radius:4px}
.row{display:grid;grid-template-columns:repeat(auto-fit,minmax(420px,1fr));gap:1rem}
figure{margin:0 0 1rem;background:#fff;border:1px solid #ddd;border-radius:4px;padding:.5rem;
min-width:0}
figcaption{font-size:.88rem;color:#444;margin-top:.3rem}
table{border-collapse:collapse;font-size:.86rem;background:#fff;margin:.3rem 0 1rem}
th,td{border:1px solid #ddd;padding:.22rem .5rem;text-align:left;vertical-align:top;
white-space:nowrap}
th{background:#eef1f4}td.n{text-align:right;font-variant-numeric:tabular-nums}
.scroll{max-height:32rem;overflow:auto;border:1px solid #ddd}
.scroll table{margin:0}
.wide{overflow-x:auto;max-width:100%}
ul.arcs{columns:4 12rem;font-size:.9rem}
code{background:#eef1f4;padding:0 .2rem;border-radius:3px}
"""

NAV = (
    ("index.html", "Overview"),
    ("dataset.html", "Dataset"),
    ("recovery.html", "Recovery"),
    ("costs.html", "Learned costs"),
    ("day.html", "Through a day"),
    ("routes.html", "Routes"),
    ("weights.html", "Training weights"),
    ("arcs.html", "Arcs"),
    ("benefit.html", "Planning benefit"),
    ("windows.html", "Routes by window"),
    ("grid.html", "Grid testbed"),
    ("traces.html", "Trace viewer"),
)


@cache
def environment() -> jinja2.Environment:
    """The report's template environment: package templates, autoescape on for every file."""
    return jinja2.Environment(
        loader=jinja2.PackageLoader("pipeline.interfaces.report", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )


def macro(template: str, name: str) -> Any:
    """A macro of a template file (it returns Markup)."""
    return getattr(environment().get_template(template).module, name)


def join(parts: Iterable[str]) -> Markup:
    """Pieces of a page in order: Markup kept, anything else escaped."""
    return Markup("").join(parts)


def cell(value: object) -> tuple[bool, str]:
    """One table cell as (numeric, text): numbers right-aligned with fixed formatting, None empty,
    Markup (a link) kept as it is, any other text escaped."""
    if value is None:
        return False, ""
    if isinstance(value, Markup):
        return False, value
    if isinstance(value, bool):
        return False, "yes" if value else "no"
    if isinstance(value, int):
        return True, str(value)
    if isinstance(value, float):
        return True, fmt_float(value)
    return False, str(value)


def fmt_float(x: float, digits: int = 3) -> str:
    """A float with a fixed number of decimals (NaN and infinities spelled out)."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    s = f"{x:.{digits}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s


def table(
    header: Sequence[object], rows: Sequence[Sequence[object]], *, scroll: bool = False
) -> Markup:
    """An HTML table; every header and value escaped."""
    out: Markup = macro("parts.html", "table")(
        list(header), [[cell(v) for v in r] for r in rows], scroll
    )
    return out


def figure(svg: Markup, caption: str = "") -> Markup:
    """A figure box around an SVG (Markup), with an escaped caption."""
    out: Markup = macro("parts.html", "figure")(svg, caption)
    return out


def row(*figures: Markup) -> Markup:
    """Figures side by side (wrapping on a narrow screen)."""
    out: Markup = macro("parts.html", "row")(figures)
    return out


def para(text: str) -> Markup:
    """A paragraph of note text."""
    out: Markup = macro("parts.html", "para")(text)
    return out


def heading(text: str) -> Markup:
    """A section heading (h2)."""
    out: Markup = macro("parts.html", "heading")(text)
    return out


def bullets(items: Iterable[object], cls: str = "") -> Markup:
    """A list, one item per element (Markup kept, text escaped)."""
    out: Markup = macro("parts.html", "bullets")(list(items), cls)
    return out


def notice(what: str, how: str) -> Markup:
    """'what: run how.' in a notice box (a figure whose input is missing or unusable)."""
    out: Markup = macro("parts.html", "notice")(what, how)
    return out


def missing(what: str, how: str) -> Markup:
    """The notice for a figure whose input is not computed yet."""
    return notice(f"{what}: not computed yet", how)


def link(href: str, text: str) -> Markup:
    """A link; href and text escaped."""
    out: Markup = macro("parts.html", "link")(href, text)
    return out


def page(title: str, body: Markup) -> str:
    """A complete HTML document: the navigation, the title and the body (Markup)."""
    tpl = environment().get_template("page.html")
    return tpl.render(title=title, body=body, css=Markup(CSS), nav=NAV)
