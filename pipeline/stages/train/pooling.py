"""Pooled priors: every arc shrunk toward the tree of its group of arcs (partial pooling).

An arc's group is the smallest of its corridor, its type and all arcs whose other arcs have
``min_events`` events (``group_priors``); the group's tree leaves out the features whose effect
goes through an arc's own geometry (``ARC_SPECIFIC``). In each cell of (own leaf, group leaf)
the weight is the partial-pooling mean of the arc's events and the group's prior scaled by the
arc's factor and its cell factor in that group leaf (``pooled_rows``): an arc keeps its own tree
where its data are dense and borrows the group's pattern (a lunch crowd it saw too rarely) where
they are not, and keeps its own level in a group leaf where the group's arcs part (a slowdown on
some of them only, ``_cell_spreads``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import polars as pl
from scipy.stats import chi2

from pipeline.model import costs
from pipeline.model.costs import CATEGORICAL, FEATURES, NUMERIC, TrainingSettings
from pipeline.model.world import Arc, World
from pipeline.stages.train.extents import extent_rows_with_paths, open_end_rows
from pipeline.stages.train.leaves import in_row, rule_text
from pipeline.stages.train.trees import MIN_LEAF, FittedTree, feature_ranges, fit_arc_tree

GROUP_LEVELS = ("corridor", "type", "global")


def _group_key(arc: Arc, level: str) -> str:
    """The group of ``arc`` at a level: 'door/A' (type/corridor), 'door' (type) or 'all'."""
    if level == "corridor":
        return f"{arc.type}/{arc.corridor}"
    return arc.type if level == "type" else "all"


@dataclass(frozen=True)
class GroupPrior:
    """A group's tree and the spread of its arcs' ratios to it (partial pooling)."""

    level: str
    key: str
    tree: FittedTree
    within_var: float  # sigma^2: variance of one event's ratio around its arc's mean ratio
    between_var: float  # tau^2: variance of the arcs' mean ratios around their center
    strength: float  # k = sigma^2 / tau^2, in events
    center: float  # the typical arc's mean ratio (median over arcs): where factors shrink to
    rows: list[dict[str, Any]]  # the tree's leaf rows, open ends cut to the events (open_end_rows)
    cells: dict[
        int, tuple[float, float, float]
    ]  # per row ("leaf"): cell factors' sigma^2, k, center
    held: dict[str, Any]  # the features its tree holds constant, at their values


def _ratio_spread(
    ratio: np.ndarray, arc: np.ndarray, w: np.ndarray, min_events: int
) -> tuple[float, float, float]:
    """(sigma^2, tau^2, center) of weight ratios: within arcs, between the arcs' means and
    their median (method of moments, over arcs with at least MIN_LEAF events; tau^2 from
    min_events and center 1 if it cannot be). The prior strength is k = sigma^2 / tau^2
    (empirical Bayes on the group's arcs); the center is the median arc's, not 1 (the
    event-weighted mean, i.e. the busiest arcs')."""
    df = pl.DataFrame({"arc": arc, "r": ratio, "w": w})
    per = (
        df.group_by("arc")
        .agg(
            n=pl.len(),
            sw=pl.col("w").sum(),
            m=(pl.col("r") * pl.col("w")).sum() / pl.col("w").sum(),
        )
        .sort("arc")
    )
    df = df.join(per.select("arc", "m"), on="arc")
    r, m, w = (df[c].to_numpy() for c in ("r", "m", "w"))
    sigma2 = float(((r - m) ** 2 * w).sum() / max(float(w.sum()), 1e-12))
    sigma2 = max(sigma2, 1e-6)
    big = per.filter(pl.col("n") >= MIN_LEAF)
    floor = sigma2 / (10.0 * min_events)  # at most 10 x min_events events of prior strength
    if big.height < 3:
        return sigma2, sigma2 / min_events, 1.0
    m = big["m"].to_numpy()
    center = float(np.median(m))
    tau2 = float(np.mean((m - center) ** 2) - np.mean(sigma2 / big["sw"].to_numpy()))
    return sigma2, max(tau2, floor), center


def _fit_group(
    events: pl.DataFrame, level: str, key: str, settings: TrainingSettings
) -> GroupPrior:
    """The tree of one group's events (the _held features left out) and its ratio spread."""
    held = _held(settings)
    X = _group_view(events.select(FEATURES), held)
    y = events["weight"].to_numpy().astype(np.float64)
    w = events["sample_weight"].to_numpy().astype(np.float64)
    tree = fit_arc_tree(X, y, w, seed=settings.seed, one_se=settings.one_se, folds=settings.folds)
    # queries are clamped to the group's ranges: those of its events, not of the held constants
    tree = replace(tree, ranges=feature_ranges(events))
    ratio = y / tree.predict(X)
    sigma2, tau2, center = _ratio_spread(ratio, events["arc"].to_numpy(), w, settings.min_events)
    rows = open_end_rows(tree, X, w, events["trace"].to_numpy())
    cells = _cell_spreads(rows, X, ratio, events["arc"].to_numpy(), w, settings)
    return GroupPrior(level, key, tree, sigma2, tau2, sigma2 / tau2, center, rows, cells, held)


def _cell_spreads(
    rows: list[dict[str, Any]],
    X: pl.DataFrame,
    ratio: np.ndarray,
    arc: np.ndarray,
    w: np.ndarray,
    settings: TrainingSettings,
) -> dict[int, tuple[float, float, float]]:
    """Per group row with events: (sigma^2, k, center) of the arcs' cell factors there, an
    arc's cell factor being its ratio in the row over its ratio everywhere. Where the group's
    arcs agree (_arcs_agree) the factors shrink toward 1, the group's value, with the strongest
    k; where they part (a slowdown on some of them only) toward the typical arc's, with k from
    their spread (_ratio_spread), so each arc keeps its own level there and one without events
    there gets the typical arc's. Empty unless ``settings.cell_factors``."""
    if not settings.cell_factors:
        return {}
    df = pl.DataFrame({"arc": arc, "r": ratio, "w": w})
    overall = df.group_by("arc").agg(f=(pl.col("r") * pl.col("w")).sum() / pl.col("w").sum())
    rel = df.join(overall, on="arc", how="left", maintain_order="left")
    rel_ratio = (rel["r"] / rel["f"]).to_numpy()
    out: dict[int, tuple[float, float, float]] = {}
    for r in rows:
        hit = in_row(r, X)
        if r["events"] == 0 or not hit.any():
            continue
        sigma2, tau2, center = _ratio_spread(rel_ratio[hit], arc[hit], w[hit], settings.min_events)
        if _arcs_agree(rel_ratio[hit], arc[hit], w[hit], sigma2, settings.cell_alpha):
            tau2, center = sigma2 / (10.0 * settings.min_events), 1.0  # _ratio_spread's floor
        out[int(r["leaf"])] = (sigma2, sigma2 / tau2, center)
    return out


def _arcs_agree(
    rel_ratio: np.ndarray, arc: np.ndarray, w: np.ndarray, sigma2: float, alpha: float
) -> bool:
    """Whether the arcs' mean cell ratios (arcs with MIN_LEAF events) are consistent with 1,
    all of them: the homogeneity test Q = sum of sample weight x (mean - 1)^2 / sigma^2, chi^2
    with one degree of freedom per arc, not rejected at level ``alpha``. A between-arc spread
    estimated from a few events per arc is mostly noise; the cell keeps the group's level."""
    df = pl.DataFrame({"arc": arc, "r": rel_ratio, "w": w})
    per = df.group_by("arc").agg(
        n=pl.len(), sw=pl.col("w").sum(), m=(pl.col("r") * pl.col("w")).sum() / pl.col("w").sum()
    )
    big = per.filter(pl.col("n") >= MIN_LEAF)
    if big.height < 3:
        return True
    q = float((big["sw"].to_numpy() * (big["m"].to_numpy() - 1.0) ** 2).sum() / sigma2)
    return bool(chi2.sf(q, big.height) > alpha)


def _own_cells(
    X: pl.DataFrame, w: np.ndarray, runs: np.ndarray, tree: FittedTree | None
) -> tuple[dict[int, dict[str, Any]], dict[int, np.ndarray], dict[int, np.ndarray]]:
    """The arc's own rows (its tree's leaves answering where their events are, extent_rows; one
    row without a tree), and per row: the events that are its cells' own (none where an
    ancestor answers: the part holds none, or only one run's), and those of the node that
    answers it (the arc's factor there is theirs)."""
    if tree is None:
        anywhere = dict.fromkeys([f"{f}_{e}" for f in NUMERIC for e in ("lo", "hi")])
        one = {**anywhere, **dict.fromkeys(CATEGORICAL), "rule": "true", "std": None}
        every = np.ones(X.height, dtype=bool)
        return {0: one}, {0: every}, {0: every}
    found, on_path = extent_rows_with_paths(tree, X, w, runs)
    rows = dict(enumerate(found))
    nowhere = np.zeros(X.height, dtype=bool)  # an ancestor's part: no cell events of its own
    inside = {i: in_row(r, X) if r["by_leaf"] else nowhere for i, r in rows.items()}
    held = {i: on_path[:, r["node"]].toarray().ravel() > 0 for i, r in rows.items()}
    return rows, inside, held


def _intersect(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any] | None:
    """The conditions of both leaf rows (None if no situation meets both)."""
    out: dict[str, Any] = {}
    for f in NUMERIC:
        lo = [v for v in (a[f"{f}_lo"], b[f"{f}_lo"]) if v is not None]
        hi = [v for v in (a[f"{f}_hi"], b[f"{f}_hi"]) if v is not None]
        out[f"{f}_lo"], out[f"{f}_hi"] = (max(lo) if lo else None), (min(hi) if hi else None)
        if lo and hi and max(lo) >= min(hi):
            return None
    for f in CATEGORICAL:
        sa, sb = a[f], b[f]
        both = sb if sa is None else sa if sb is None else sorted(set(sa) & set(sb))
        if both is not None and not both:
            return None
        out[f] = both
    out["rule"] = rule_text(out)  # each bound once, not both rows' texts side by side
    return out


# Features whose effect on a weight goes through the arc's own geometry, so that a group's arcs
# do not share it: a prior arc id means different turns on different arcs, and the speed scales
# an arc's turn and door time against its length (weight = 1 + fixed time x speed / length). In
# a group tree they only tell runs apart: a run crosses several of the group's arcs at one speed,
# so a split on speed isolates a few runs and lends their situation (a quiet Saturday) to no
# query or to the wrong one. An arc's own tree still splits on both.
ARC_SPECIFIC = {"prior_arc": -1, "speed_cm_s": 0.0}  # held at these values in group trees
# The goal of a leg lies beyond some of a group's arcs and not others, so in a group tree a goal
# tells the arcs apart (which part of a corridor a run drives), not a situation they share: with
# one category per goal node, ranked by mean weight, it isolates the arcs a slowdown hits and
# parts their time window. Held too unless TrainingSettings.group_goal.
GOAL_HELD = {"goal": ""}


def _held(settings: TrainingSettings) -> dict[str, Any]:
    """The features a group tree holds constant, at their values."""
    return ARC_SPECIFIC if settings.group_goal else {**ARC_SPECIFIC, **GOAL_HELD}


def _group_view(X: pl.DataFrame, held: dict[str, Any]) -> pl.DataFrame:
    """X (the FEATURES columns) as a group tree sees it: the ``held`` features constant."""
    return X.with_columns(pl.lit(v, dtype=X[f].dtype).alias(f) for f, v in held.items())


def pooled_rows(
    arc: int, own: pl.DataFrame, tree: FittedTree | None, prior: GroupPrior
) -> list[dict[str, Any]]:
    """Leaf rows of an arc shrunk toward its group: one per (own leaf, group leaf) cell.

    The own rows are the arc's tree's leaves, each answering only where its events are
    (extent_rows; elsewhere an ancestor answers, and the arc's factor there is the ancestor's).
    In the cell of own row l and group leaf j the weight is (n w + k p) / (n + k): n, w = the
    sample weight and mean of the arc's events in the cell, k = the group's prior strength, p =
    the group leaf's weight times the arc's factor in l (its mean ratio to the group tree there,
    shrunk toward the group's center, its typical arc's ratio, with the same k) times its cell
    factor in j (its events' ratio over their own leaf's factor in j, shrunk toward j's center
    with j's own strength: ``GroupPrior.cells``; 1 without cell factors). An arc without
    a tree of its own is one leaf l; one never traversed has no events in any cell, so it gets
    the group tree itself, with the between-arc spread as its uncertainty.
    """
    X = own.select(FEATURES)
    y = own["weight"].to_numpy().astype(np.float64)
    w = own["sample_weight"].to_numpy().astype(np.float64)
    g_tree = prior.tree
    g_rows = {int(r["leaf"]): r for r in prior.rows}
    g_idx = np.full(own.height, -1, dtype=np.int64)
    g_val = np.ones(own.height)
    for j, gr in g_rows.items():  # the rows partition the situations (the arc's events among them)
        hit = in_row(gr, _group_view(X, prior.held))
        g_idx[hit], g_val[hit] = j, gr["weight"]
    ratio = y / g_val
    l_rows, in_ls, at_ls = _own_cells(X, w, own["trace"].to_numpy(), tree)
    # queries are clamped to the group's range, which holds the arc's own: a crowd the group saw
    # at hours the arc was never traversed is still lent to it
    ranges = g_tree.ranges
    k, width = prior.strength, len(g_rows)
    factors: dict[int, tuple[float, float]] = {}
    own_factor = np.ones(own.height)  # per event: the factor of the own row it lies in
    for node, lr in sorted(l_rows.items()):
        n_l = float(w[at_ls[node]].sum())
        f_l = (float((ratio * w)[at_ls[node]].sum()) + k * prior.center) / (n_l + k)
        factors[node] = (f_l, prior.within_var / (n_l + k))
        own_factor[in_row(lr, X)] = f_l
    cell_ratio = ratio / own_factor
    cells = {j: _cell_factor(cell_ratio, w, g_idx == j, prior.cells.get(j)) for j in g_rows}
    rows: list[dict[str, Any]] = []
    for node, lr in sorted(l_rows.items()):
        in_l = in_ls[node]
        factor, var_f = factors[node]
        for j, gr in sorted(g_rows.items()):
            cond = _intersect(lr, gr)
            if cond is None:
                continue
            cell = in_l & (g_idx == j)
            n = float(w[cell].sum())
            mean = float((w * y)[cell].sum()) / n if n > 0 else 0.0
            g, var_g = cells[j]
            p = factor * g * gr["weight"]
            value = (n * mean + k * p) / (n + k)
            std = lr["std"] if lr["std"] is not None else factor * g * gr["std"]
            se_own = std / float(np.sqrt(max(n, 1.0)))
            se_p = g * float(np.sqrt(factor**2 * gr["se"] ** 2 + gr["weight"] ** 2 * var_f))
            se_p = float(np.hypot(se_p, factor * gr["weight"] * np.sqrt(var_g)))
            row = {
                **cond,
                "arc": arc,
                "leaf": node * width + j,
                "weight": value,
                "events": int(cell.sum()),
                "sample_weight": n + k,
                "deviance": float((w * (y - value) ** 2)[cell].sum()),
                "level": "arc" if tree is not None else prior.level,
                "grp": prior.key,
                "arc_events": own.height,
                "factor": factor,
                "std": std,
                "se": float(np.sqrt(n**2 * se_own**2 + k**2 * se_p**2)) / (n + k),
            }
            for f in NUMERIC:
                row[f"{f}_min"], row[f"{f}_max"] = ranges[f]
            rows.append({name: row[name] for name in costs.leaf_schema().names})
    return rows


def _cell_factor(
    cell_ratio: np.ndarray,
    w: np.ndarray,
    in_j: np.ndarray,
    spread: tuple[float, float, float] | None,
) -> tuple[float, float]:
    """(g, its variance): the arc's ratio to its own factor over its events in a group row,
    shrunk toward the row's center with its strength (1, 0 where the row has none)."""
    if spread is None:
        return 1.0, 0.0
    sigma2, k, center = spread
    n = float(w[in_j].sum())
    return (float((cell_ratio * w)[in_j].sum()) + k * center) / (n + k), sigma2 / (n + k)


def group_priors(
    events: pl.DataFrame, world: World, settings: TrainingSettings
) -> dict[int, GroupPrior]:
    """Per arc of ``world``: the prior of the smallest group whose other arcs have at least
    ``min_events`` events (none if not even all arcs together have)."""
    known = events.filter(pl.col("arc").is_in(sorted(world.arcs)))
    counts = dict(known.group_by("arc").len().sort("arc").iter_rows())
    fitted: dict[tuple[str, str], GroupPrior] = {}
    out: dict[int, GroupPrior] = {}
    for arc in sorted(world.arcs):
        for level in GROUP_LEVELS:
            key = _group_key(world.arcs[arc], level)
            members = [a for a in sorted(world.arcs) if _group_key(world.arcs[a], level) == key]
            others = sum(counts.get(a, 0) for a in members if a != arc)
            if others < settings.min_events:
                continue
            if (level, key) not in fitted:
                group = known.filter(pl.col("arc").is_in(members))
                fitted[(level, key)] = _fit_group(group, level, key, settings)
            out[arc] = fitted[(level, key)]
            break
    return out
