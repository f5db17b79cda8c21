"""The page pieces: templates autoescape everything but the Markup the macros return, cells
format by type, a page has the navigation and no script."""

from __future__ import annotations

import math

import pytest
from markupsafe import Markup

from pipeline.interfaces.report import render

EVIL = "<script>alert('x')</script>"
ESCAPED = "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;"


def test_every_template_autoescapes() -> None:
    env = render.environment()
    names = env.list_templates()
    assert {"page.html", "parts.html", "svg.xml"} <= set(names)
    for name in names:
        assert env.get_template(name).environment.autoescape is True


def test_cells_format_by_type() -> None:
    assert render.cell(None) == (False, "")
    assert render.cell(True) == (False, "yes") and render.cell(False) == (False, "no")
    assert render.cell(12) == (True, "12")
    assert render.cell(1 / 3) == (True, "0.333")
    assert render.cell("A1") == (False, "A1")


@pytest.mark.parametrize(
    ("x", "text"),
    [(2.0, "2.000"), (-0.0001, "0.000"), (-1.5, "-1.500"), (math.nan, "NaN"),
     (math.inf, "inf"), (-math.inf, "-inf")],
)  # fmt: skip
def test_fmt_float_is_fixed_and_has_no_negative_zero(x: float, text: str) -> None:
    assert render.fmt_float(x) == text


def test_table_escapes_headers_and_values_and_right_aligns_numbers() -> None:
    got = render.table([EVIL, "n"], [[EVIL, 3], [None, 0.5]])
    assert isinstance(got, Markup) and "<script" not in got and got.count(ESCAPED) == 2
    assert str(got) == (
        f'<div class="wide"><table><thead><tr><th>{ESCAPED}</th><th>n</th></tr></thead><tbody>'
        f'<tr><td>{ESCAPED}</td><td class="n">3</td></tr>'
        '<tr><td></td><td class="n">0.500</td></tr></tbody></table></div>'
    )
    assert str(render.table(["a"], [], scroll=True)).startswith('<div class="scroll"><table>')


def test_pieces_escape_text_and_keep_markup() -> None:
    fig = render.figure(Markup("<svg></svg>"), EVIL)
    assert str(fig) == f"<figure><svg></svg><figcaption>{ESCAPED}</figcaption></figure>"
    assert str(render.figure(Markup("<svg/>"))) == "<figure><svg/></figure>"
    assert str(render.row(fig, fig)) == f'<div class="row">{fig}{fig}</div>'
    assert str(render.para(EVIL)) == f'<p class="note">{ESCAPED}</p>'
    assert str(render.heading(EVIL)) == f"<h2>{ESCAPED}</h2>"
    assert str(render.link('x.html" onclick="y', EVIL)) == (
        f'<a href="x.html&#34; onclick=&#34;y">{ESCAPED}</a>'
    )
    assert str(render.missing("trees", EVIL)) == (
        f'<p class="missing">trees: not computed yet: run <code>{ESCAPED}</code>.</p>'
    )
    assert str(render.bullets([EVIL, render.link("a.html", "a")], "arcs")) == (
        f'<ul class="arcs"><li>{ESCAPED}</li><li><a href="a.html">a</a></li></ul>'
    )
    assert str(render.join([render.heading("h"), EVIL])) == f"<h2>h</h2>{ESCAPED}"


def test_page_has_the_navigation_the_title_and_no_script() -> None:
    html = render.page(EVIL, render.para("body"))
    assert html.startswith('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">')
    assert html.endswith('<p class="note">body</p></main></body></html>\n')
    assert f"<title>{ESCAPED} - sitcost</title>" in html and f"<h1>{ESCAPED}</h1>" in html
    for href, text in render.NAV:
        assert f'<a href="{href}">{text}</a>' in html
    assert "<script" not in html and render.CSS in html
