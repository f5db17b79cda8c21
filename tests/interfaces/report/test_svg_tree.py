"""SVG trees: a real fit's splits and leaves."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import polars as pl

from pipeline.interfaces.report import svg_tree
from pipeline.model.costs import FEATURES
from pipeline.stages.train import fit_arc_tree, tree_doc

NS = "{http://www.w3.org/2000/svg}"


def parse(s: str) -> ET.Element:
    """The SVG as XML (it must be well-formed)."""
    return ET.fromstring(s)


def test_tree_of_a_real_fit_shows_its_splits_and_leaves() -> None:
    rng = np.random.default_rng(0)
    n = 200
    ct = rng.integers(8 * 3600, 17 * 3600, n)
    lunch = (ct >= 41400) & (ct < 48600)
    y = np.where(lunch, 4.0, 1.0) * rng.lognormal(0, 0.05, n)
    X = pl.DataFrame(
        {
            "ct_s": ct,
            "day_of_week": rng.integers(1, 6, n),
            "speed_cm_s": 35.0,
            "prior_arc": -1,
            "goal": rng.choice(["O1", "<O2>"], n),
            "year": 2024,
            "month": 3,
            "date": 6,
        }
    ).select(FEATURES)
    fitted = fit_arc_tree(X, y, np.ones(n), seed=0, folds=5)
    doc = tree_doc(12, fitted, 0, 5)
    out = svg_tree.tree_svg(doc, "arc 12")
    parse(out)
    leaves = doc["chosen"]["leaves"]
    assert leaves >= 3
    assert len(re.findall(r">leaf \d+<", out)) == leaves
    assert "ct_s &lt;= " in out and "(13:30)" in out  # the end of lunch, as clock time
    assert "<O2>" not in out
