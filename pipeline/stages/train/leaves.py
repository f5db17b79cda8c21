"""A fitted tree as the lookup's leaf rows and as its tree file; a leaf row's conditions."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from pipeline.model import costs
from pipeline.model.costs import CATEGORICAL, FEATURES, NUMERIC
from pipeline.stages.train.trees import MIN_LEAF, MIN_SPLIT, FittedTree


def leaf_rows(arc: int, fitted: FittedTree) -> list[dict[str, Any]]:
    """One row per leaf of the tree in the leaf table's columns, leaves in node-id order."""
    t = fitted.model.tree_
    lo = {f: -np.inf for f in FEATURES}
    hi = {f: np.inf for f in FEATURES}
    rows: list[dict[str, Any]] = []

    def walk(node: int, lo: dict[str, float], hi: dict[str, float]) -> None:
        if t.children_left[node] < 0:
            rows.append(_leaf_row(arc, fitted, node, lo, hi))
            return
        f, thr = FEATURES[t.feature[node]], float(t.threshold[node])
        walk(int(t.children_left[node]), lo, {**hi, f: min(hi[f], thr)})
        walk(int(t.children_right[node]), {**lo, f: max(lo[f], thr)}, hi)

    walk(0, lo, hi)
    return sorted(rows, key=lambda r: int(r["leaf"]))


def _leaf_row(
    arc: int, fitted: FittedTree, node: int, lo: dict[str, float], hi: dict[str, float]
) -> dict[str, Any]:
    t = fitted.model.tree_
    sw = float(t.weighted_n_node_samples[node])
    std = float(np.sqrt(max(float(t.impurity[node]), 0.0)))
    n_eff = sw**2 / float(fitted.leaf_w2[node]) if fitted.leaf_w2[node] > 0 else 1.0
    row: dict[str, Any] = {
        "arc": arc,
        "leaf": node,
        "weight": float(t.value[node, 0, 0]),
        "events": int(t.n_node_samples[node]),
        "sample_weight": sw,
        "deviance": float(t.impurity[node]) * sw,
        "level": "arc",
        "grp": "",
        "arc_events": fitted.events,
        "factor": 1.0,
        "std": std,
        "se": std / float(np.sqrt(n_eff)),
    }
    for f in NUMERIC:
        row[f"{f}_lo"] = None if lo[f] == -np.inf else lo[f]
        row[f"{f}_hi"] = None if hi[f] == np.inf else hi[f]
    for f in CATEGORICAL:
        order = fitted.categories[f]
        unbounded = lo[f] == -np.inf and hi[f] == np.inf
        row[f] = None if unbounded else sorted(c for r, c in enumerate(order) if lo[f] < r <= hi[f])
    row["rule"] = rule_text(row)
    for f in NUMERIC:
        row[f"{f}_min"], row[f"{f}_max"] = fitted.ranges[f]
    return {name: row[name] for name in costs.leaf_schema().names}


def tree_doc(arc: int, fitted: FittedTree, seed: int, folds: int) -> dict[str, Any]:
    """The tree file's content: structure, category orders, CV curve and the choice made."""
    t = fitted.model.tree_
    feature = [FEATURES[f] if f >= 0 else None for f in t.feature.tolist()]
    return {
        "arc": arc,
        "events": fitted.events,
        "features": list(FEATURES),
        "categories": fitted.categories,
        "ranges": fitted.ranges,
        "params": {
            "criterion": "squared_error",
            "min_samples_split": MIN_SPLIT,
            "min_samples_leaf": MIN_LEAF,
            "folds": folds,
            "seed": seed,
            "rule": "one_se" if fitted.one_se else "min_cv",
        },
        "cv": {
            "folds": fitted.curve.folds,
            "alphas": fitted.curve.alphas.tolist(),
            "leaves": fitted.curve.leaves.tolist(),
            "mean_mse": fitted.curve.mean_mse.tolist(),
            "std_mse": fitted.curve.std_mse.tolist(),
        },
        "chosen": {
            "index": fitted.chosen,
            "alpha": float(fitted.curve.alphas[fitted.chosen]),
            "leaves": fitted.n_leaves,
            "nodes": fitted.n_nodes,
        },
        "nodes": {
            "feature": feature,
            "threshold": [
                None if f is None else x for f, x in zip(feature, t.threshold.tolist(), strict=True)
            ],
            "left": t.children_left.tolist(),
            "right": t.children_right.tolist(),
            "weight": t.value[:, 0, 0].tolist(),
            "events": t.n_node_samples.tolist(),
            "sample_weight": t.weighted_n_node_samples.tolist(),
            "deviance": (t.impurity * t.weighted_n_node_samples).tolist(),
        },
    }


def rule_text(row: dict[str, Any]) -> str:
    """A leaf row's conditions as text (the form of a leaf row's rule)."""
    rule = []
    for f in NUMERIC:
        if row[f"{f}_lo"] is not None:
            rule.append(f"{f} > {row[f'{f}_lo']!r}")
        if row[f"{f}_hi"] is not None:
            rule.append(f"{f} <= {row[f'{f}_hi']!r}")
    for f in CATEGORICAL:
        if row[f] is not None:
            rule.append(f"{f} in ({', '.join(repr(c) for c in row[f])})")
    return " and ".join(rule) or "true"


def in_row(row: dict[str, Any], X: pl.DataFrame) -> np.ndarray:
    """Which rows of X (the FEATURES columns) meet a leaf row's conditions."""
    ok = np.ones(X.height, dtype=bool)
    for f in NUMERIC:
        x = X[f].cast(pl.Float32).to_numpy().astype(np.float64)
        if row[f"{f}_lo"] is not None:
            ok &= x > row[f"{f}_lo"]
        if row[f"{f}_hi"] is not None:
            ok &= x <= row[f"{f}_hi"]
    for f in CATEGORICAL:
        if row[f] is not None:
            ok &= X[f].is_in(row[f]).to_numpy()
    return ok
