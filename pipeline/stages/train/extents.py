"""Where a tree's nodes answer: each leaf only where its events are, an ancestor elsewhere.

A node, of a group's tree or an arc's own, answers only where its events are: not at all if they
all come from one run (one situation, however many events), else on the days of the week it has
events of and, on a side of the time of day that no split on its path bounds, as far as its
events reach; elsewhere the deepest ancestor whose events are there answers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from pipeline.model.costs import FEATURES
from pipeline.stages.train.leaves import leaf_rows, rule_text
from pipeline.stages.train.trees import FittedTree

Span = tuple[float | None, float | None]  # (lo, hi] along ct_s; None: unbounded
Days = frozenset[Any]  # day_of_week codes
Extent = tuple[Span, Days]  # where a node's events are: along ct_s, and their days


def _node_extents(
    fitted: FittedTree, X: pl.DataFrame, runs: np.ndarray
) -> tuple[list[Extent | None], np.ndarray, Any]:
    """Per node of a tree trained on X (events of ``runs``): where it answers (the root:
    everywhere; a node whose events all come from one run: nowhere; another node: its events'
    days, and along ct_s as far as its events reach on a side no split on its path bounds), its
    parent, and the events' decision paths (CSC, events x nodes)."""
    t = fitted.model.tree_
    Xm = fitted.encode(X)
    ct = Xm[:, FEATURES.index("ct_s")].astype(np.float32).astype(np.float64)
    day = X["day_of_week"].to_numpy()
    on_path = fitted.model.decision_path(Xm).tocsc()
    f_ct = FEATURES.index("ct_s")
    parent = np.full(t.node_count, -1)
    bounded = [(False, False)] * t.node_count  # does a split on the path bound (lo, hi)?
    for node in range(t.node_count):  # parents come before their children
        left, right = int(t.children_left[node]), int(t.children_right[node])
        if left < 0:
            continue
        parent[left] = parent[right] = node
        lo, hi = bounded[node]
        split = t.feature[node] == f_ct
        bounded[left], bounded[right] = (lo, hi or split), (lo or split, hi)
    extents: list[Extent | None] = [((None, None), frozenset(fitted.categories["day_of_week"]))]
    for node in range(1, t.node_count):
        idx = on_path[:, node].nonzero()[0]
        if np.unique(runs[idx]).size < 2:  # one run is one situation, however many events
            extents.append(None)
            continue
        x = ct[idx]
        lo, hi = bounded[node]
        below = float(np.nextafter(np.float32(x.min()), np.float32(-np.inf)))
        span = (None if lo else below, None if hi else float(x.max()))
        extents.append((span, frozenset(day[idx].tolist())))
    return extents, parent, on_path


def _cut(a: Span, b: Span) -> Span | None:
    lo = max((v for v in (a[0], b[0]) if v is not None), default=None)
    hi = min((v for v in (a[1], b[1]) if v is not None), default=None)
    return None if lo is not None and hi is not None and lo >= hi else (lo, hi)


def _outside(a: Span, b: Span) -> list[Span]:
    """The parts of a outside b."""
    out: list[Span] = []
    if b[0] is not None and (a[0] is None or a[0] < b[0]):
        out.append((a[0], b[0] if a[1] is None else min(a[1], b[0])))
    if b[1] is not None and (a[1] is None or a[1] > b[1]):
        out.append((b[1] if a[0] is None else max(a[0], b[1]), a[1]))
    return [s for s in out if s[0] is None or s[1] is None or s[0] < s[1]]


def extent_rows(
    fitted: FittedTree, X: pl.DataFrame, w: np.ndarray, runs: np.ndarray
) -> list[dict[str, Any]]:
    """Leaf rows of a tree whose leaves answer only where their events are (extent_rows_with_paths)."""
    return extent_rows_with_paths(fitted, X, w, runs)[0]


def extent_rows_with_paths(
    fitted: FittedTree, X: pl.DataFrame, w: np.ndarray, runs: np.ndarray
) -> tuple[list[dict[str, Any]], Any]:
    """Leaf rows of a tree (trained on X, w; each event's run in ``runs``) whose leaves answer
    only where their events are (``_node_extents``); elsewhere in a leaf's region the deepest
    ancestor whose events are there answers (the root: everywhere). Each row names the node
    that answers it (``node``) and whether that is its leaf (``by_leaf``), with the events'
    decision paths (CSC, events x nodes), so a caller need not walk the tree again.

    A leaf that no split on ct_s bounds below (or above) claims every earlier (later) hour of the
    day, though its events may all lie near its other edge; a leaf holds days of the week it has
    no event of when the category order puts them between its days, or when it never split on
    the day at all: a few events at a lunch crowd's edge, split off by their day, would price
    every morning of those days as the crowd, and a weekday crowd would be lent to Saturday. A
    side that a split on ct_s bounds is left as it is: the split was chosen on events of both
    sides.
    """
    t = fitted.model.tree_
    extents, parent, on_path = _node_extents(fitted, X, runs)
    root = extents[0]
    assert root is not None
    every = root[1]
    rows: list[dict[str, Any]] = []
    for leaf in leaf_rows(-1, fitted):
        node, days0 = int(leaf["leaf"]), leaf["day_of_week"]
        left: list[Extent] = [
            ((leaf["ct_s_lo"], leaf["ct_s_hi"]), every if days0 is None else frozenset(days0))
        ]
        while left:
            here = extents[node]
            if here is None:  # one run's events: the parent answers all of the node's region
                node = int(parent[node])
                continue
            span_n, days_n = here
            if node == 0:  # the root answers whatever is left, on any day
                days_n = frozenset().union(*(d for _, d in left))
            idx = on_path[:, node].nonzero()[0]
            sw, w2 = float(w[idx].sum()), float((w[idx] ** 2).sum())
            std = float(np.sqrt(max(float(t.impurity[node]), 0.0)))
            rest: list[Extent] = []
            for span, days in left:
                part, on = _cut(span, span_n), days & days_n
                if part is not None and on:
                    row = {**leaf, "ct_s_lo": part[0], "ct_s_hi": part[1], "leaf": len(rows)}
                    row["day_of_week"] = None if days0 is None and on == every else sorted(on)
                    if node != int(leaf["leaf"]):  # no event of the tree in this part
                        row |= {"weight": float(t.value[node, 0, 0]), "events": 0}
                        row |= {"deviance": 0.0, "std": std, "se": std / float(np.sqrt(sw**2 / w2))}
                    row["rule"], row["node"] = rule_text(row), node
                    row["by_leaf"] = node == int(leaf["leaf"])
                    rows.append(row)
                rest += [(o, days) for o in _outside(span, span_n)]
                if part is not None and days - days_n:
                    rest.append((part, days - days_n))
            left = rest
            node = int(parent[node])
    return rows, on_path


def open_end_rows(
    fitted: FittedTree, X: pl.DataFrame, w: np.ndarray, runs: np.ndarray
) -> list[dict[str, Any]]:
    """A group tree's leaf rows, each leaf answering only where its events are (extent_rows)."""
    rows = extent_rows(fitted, X, w, runs)
    return [{k: v for k, v in r.items() if k not in ("node", "by_leaf")} for r in rows]
