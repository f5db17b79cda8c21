"""Stage 4, train: one pruned regression tree per arc (paper section 4), exported as the lookup.

Each arc's tree is grown by reduction in squared error until nodes are small (S-PLUS ``tree``
defaults, as in the paper: no split of a node under 10 events, no child under 5) or pure, then
pruned by K-fold cross-validation over its cost-complexity path: the subtree with the lowest mean
CV error, or with the one-standard-error rule the smallest subtree within one standard error of
it. Sample weight = support (times an optional age weight, see ``sql/training_set.sql``).

Categorical features (day_of_week, prior_arc, goal) are coded by the rank of their weighted mean
weight on the arc's data, and the trees split the codes as ordinal. For squared error, ordering a
nominal feature's categories by mean response and splitting that order finds the best binary
partition (Fisher 1958; Breiman et al. 1984, sec. 9.4), with k-1 candidate splits instead of
2^(k-1)-1, and a leaf's condition is a set of categories. scikit-learn 1.9's
DecisionTreeRegressor has no categorical splits (only HistGradientBoosting has), so this is the
way to get them. The order is computed once per arc, not per node: exact at the root, an
approximation deeper down where the category means may order differently. The same order is used
in every CV fold (it is fitted on all of the arc's data, so the CV error is slightly optimistic
for category splits; it only steers the choice of tree size).

Pooled prior (``--prior pooled``, the default): every arc is shrunk toward the tree of the
smallest group of arcs it belongs to whose other arcs have ``min_events`` events (level
``corridor``: same type and corridor; ``type``; ``global``: every arc). The group tree is fitted
on the whole group's events without the features whose effect goes through an arc's own
geometry (``ARC_SPECIFIC``: the prior arc and the speed); in a group tree they only tell runs
apart. In each cell of (the arc's own leaf, the group's leaf) the weight is the
partial-pooling mean (n x own mean + k x prior) / (n + k), prior = the group leaf's weight times
the arc's factor in its own leaf (its mean ratio to the group tree there, shrunk toward the
group's typical arc: the median of its arcs' mean ratios, not 1, which is the event-weighted
mean and so the busiest arcs'), and k = within-arc / between-arc variance of the ratios
(empirical Bayes on the group's arcs; ``min_events`` when it cannot be estimated). So an arc
with many events keeps its own tree where its data are dense and borrows the group's pattern (a
lunch crowd it saw too rarely) where they are not; an arc without a tree of its own (fewer than ``min_events`` events) is one own leaf, and
one never traversed gets the group tree itself, with the between-arc spread as uncertainty.
A node, of a group's tree or an arc's own, answers only where its events are: not at all if they
all come from one run (one situation, however many events), else on the days of the week it has
events of and, on a side of the time of day that no split on its path bounds, as far as its
events reach; elsewhere the deepest ancestor whose events are there answers (``extent_rows``),
and queries are clamped to the group's range.
``--prior flat`` is the paper's: trees alone, other arcs weigh 1.0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import joblib
import numpy as np
import polars as pl
import pyarrow as pa
from sklearn.model_selection import KFold
from sklearn.tree import DecisionTreeRegressor

from pipeline.core.atomic import write_json
from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.model import costs
from pipeline.model.costs import CATEGORICAL, FEATURES, NUMERIC, Situation, TrainingSettings
from pipeline.model.world import Arc, World

MIN_SPLIT = 10  # S-PLUS tree(): minsize, the smallest node that is split
MIN_LEAF = 5  # S-PLUS tree(): mincut, the smallest child of a split


@dataclass(frozen=True)
class CVCurve:
    """The CV error along the cost-complexity path, one entry per candidate subtree."""

    alphas: np.ndarray  # representative alpha of each subtree (geometric mean of its interval)
    leaves: np.ndarray  # leaves of the subtree of the full data
    mean_mse: np.ndarray  # mean over folds of the weighted held-out MSE
    std_mse: np.ndarray  # standard deviation over folds
    folds: int  # folds actually used (0: no CV, a one-leaf tree)


@dataclass(frozen=True)
class FittedTree:
    """A pruned tree, the category orders its codes come from, and how it was chosen."""

    model: DecisionTreeRegressor
    categories: dict[str, list[Any]]  # per categorical feature: categories in rank order
    ranges: dict[str, tuple[float, float]]  # per numeric feature: training min, max (float32)
    curve: CVCurve
    chosen: int  # index into the curve
    one_se: bool
    events: int
    leaf_w2: np.ndarray  # per node: sum of squared sample weights of its training events

    @property
    def n_leaves(self) -> int:
        return int(self.model.get_n_leaves())

    @property
    def n_nodes(self) -> int:
        return int(self.model.tree_.node_count)

    def encode(self, X: pl.DataFrame) -> np.ndarray:
        """Feature matrix (n, 8) in FEATURES order; unseen categories become NaN."""
        return _matrix(X, self.categories)

    def predict(self, X: pl.DataFrame) -> np.ndarray:
        """scikit-learn's predictions (NaN codes follow its missing-value rule)."""
        return np.asarray(self.model.predict(self.encode(X)), dtype=np.float64)

    def predict_situation(self, s: Situation) -> float:
        """scikit-learn's prediction for one situation (the lookup's baseline)."""
        return float(self.predict(pl.DataFrame([costs.situation_row(s)]))[0])


@dataclass(frozen=True)
class TrainResult:
    """Summary figures of one training run."""

    arcs_with_trees: int
    arcs_left_out: tuple[int, ...]
    arcs_pooled: dict[str, int]  # arcs without a tree answered by each group level
    mean_nodes: float
    mean_leaves: float
    events_min: int
    events_mean: float
    events_max: int
    files: tuple[Path, ...]


# ------------------------------------------------------------------------- feature encoding
def category_orders(X: pl.DataFrame, y: np.ndarray, w: np.ndarray) -> dict[str, list[Any]]:
    """Per categorical feature, its categories sorted by weighted mean y (ties by category)."""
    df = X.select(CATEGORICAL).with_columns(_y=pl.Series(y), _w=pl.Series(w))
    out: dict[str, list[Any]] = {}
    for f in CATEGORICAL:
        means = (
            df.group_by(f)
            .agg(m=(pl.col("_y") * pl.col("_w")).sum() / pl.col("_w").sum())
            .sort("m", f)
        )
        out[f] = means[f].to_list()
    return out


def _matrix(X: pl.DataFrame, categories: dict[str, list[Any]]) -> np.ndarray:
    cols = []
    for f in FEATURES:
        if f in categories:
            rank = {c: float(i) for i, c in enumerate(categories[f])}
            cols.append(np.array([rank.get(c, np.nan) for c in X[f].to_list()]))
        else:
            cols.append(X[f].cast(pl.Float32).to_numpy().astype(np.float64))
    return np.column_stack(cols) if cols[0].size else np.zeros((0, len(FEATURES)))


# ------------------------------------------------------------------------- pruning by CV
def _tree(seed: int, alpha: float = 0.0) -> DecisionTreeRegressor:
    return DecisionTreeRegressor(
        criterion="squared_error",
        min_samples_split=MIN_SPLIT,
        min_samples_leaf=MIN_LEAF,
        random_state=seed,
        ccp_alpha=alpha,
    )


def collapse_alphas(model: DecisionTreeRegressor) -> tuple[np.ndarray, np.ndarray]:
    """(c, parent) per node: the node is a leaf of the pruned subtree for c[t] <= alpha < c[parent].

    Weakest-link pruning as scikit-learn's (node risk = impurity x weight / root weight), done
    here because scikit-learn gives the path's alphas but not which nodes each one removes.
    """
    t = model.tree_
    n, left, right = t.node_count, t.children_left, t.children_right
    internal = np.flatnonzero(left >= 0)
    parent = np.full(n, -1)
    parent[left[internal]] = internal
    parent[right[internal]] = internal
    risk = t.impurity * t.weighted_n_node_samples / t.weighted_n_node_samples[0]
    sub_risk, sub_leaves = risk.copy(), np.ones(n)
    for node in internal[::-1]:  # children have larger ids than their parent
        sub_risk[node] = sub_risk[left[node]] + sub_risk[right[node]]
        sub_leaves[node] = sub_leaves[left[node]] + sub_leaves[right[node]]
    alpha = np.where(left >= 0, np.inf, -np.inf)
    alive = left >= 0
    while alive.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(alive, np.maximum(risk - sub_risk, 0.0) / (sub_leaves - 1), np.inf)
        weakest = g.min()
        for node in np.flatnonzero(alive & (g <= weakest)):
            if not alive[node]:  # removed with an ancestor pruned at the same alpha
                continue
            alpha[node] = weakest
            d_risk, d_leaves = risk[node] - sub_risk[node], sub_leaves[node] - 1
            up = parent[node]
            while up >= 0:
                sub_risk[up] += d_risk
                sub_leaves[up] -= d_leaves
                up = parent[up]
            stack = [node]
            while stack:
                k = stack.pop()
                alive[k] = False
                if left[k] >= 0:
                    stack += [left[k], right[k]]
    c = alpha.copy()
    for node in range(1, n):  # parents come first: c is the running minimum down each path
        c[node] = min(alpha[node], c[parent[node]])
    return c, parent


def _interval_index(
    alphas: np.ndarray, c: np.ndarray, parent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per node, the range [i0, i1) of candidate alphas for which it is a leaf."""
    upper = np.where(parent >= 0, c[np.maximum(parent, 0)], np.inf)
    return (np.searchsorted(alphas, c, side="left"), np.searchsorted(alphas, upper, side="left"))


def subtree_leaves(model: DecisionTreeRegressor, alphas: np.ndarray) -> np.ndarray:
    """Leaves of the pruned subtree at each alpha (ascending)."""
    c, parent = collapse_alphas(model)
    i0, i1 = _interval_index(alphas, c, parent)
    diff = np.zeros(alphas.size + 1)
    np.add.at(diff, i0, 1.0)
    np.add.at(diff, i1, -1.0)
    return np.cumsum(diff)[:-1].astype(np.int64)


def heldout_mse(
    model: DecisionTreeRegressor, alphas: np.ndarray, X: np.ndarray, y: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """Weighted MSE on (X, y, w) of the model's pruned subtree at each alpha (ascending)."""
    c, parent = collapse_alphas(model)
    i0, i1 = _interval_index(alphas, c, parent)
    path = model.decision_path(X).tocoo()  # every (sample, node on its path)
    value = model.tree_.value[:, 0, 0]
    err = w[path.row] * (y[path.row] - value[path.col]) ** 2
    diff = np.zeros(alphas.size + 1)
    np.add.at(diff, i0[path.col], err)
    np.add.at(diff, i1[path.col], -err)
    out: np.ndarray = np.cumsum(diff)[:-1] / w.sum()
    return out


def _candidates(path_alphas: np.ndarray) -> np.ndarray:
    """One alpha inside each subtree's interval [a_k, a_k+1): the geometric mean (as rpart)."""
    a = np.unique(np.maximum(path_alphas, 0.0))
    mids = np.where(a[:-1] > 0, np.sqrt(a[:-1] * a[1:]), a[1:] / 2)  # [0, a1): its midpoint
    return np.append(mids, a[-1] * 2.0 if a[-1] > 0 else 1.0)


def _cv_curve(
    X: np.ndarray, y: np.ndarray, w: np.ndarray, full: DecisionTreeRegressor, seed: int, folds: int
) -> CVCurve:
    path = full.cost_complexity_pruning_path(X, y, sample_weight=w)
    alphas = _candidates(np.asarray(path.ccp_alphas))
    leaves = subtree_leaves(full, alphas)
    k = min(folds, y.size)
    if k < 2 or alphas.size == 1:
        zeros = np.zeros(alphas.size)
        return CVCurve(alphas, leaves, zeros, zeros, 0)
    errs = []
    for fit_i, test_i in KFold(n_splits=k, shuffle=True, random_state=seed).split(X):
        fold = _tree(seed).fit(X[fit_i], y[fit_i], sample_weight=w[fit_i])
        errs.append(heldout_mse(fold, alphas, X[test_i], y[test_i], w[test_i]))
    e = np.array(errs)
    return CVCurve(alphas, leaves, e.mean(axis=0), e.std(axis=0, ddof=1), k)


def chosen_index(curve: CVCurve, one_se: bool) -> int:
    """The lowest mean CV error (the smaller tree on ties), or the 1-SE rule's smallest tree.

    One standard error = std over folds / sqrt(folds) at the minimum (Breiman et al. 1984).
    """
    best = int(np.flatnonzero(curve.mean_mse == curve.mean_mse.min())[-1])
    if not one_se or curve.folds < 2:
        return best
    limit = curve.mean_mse[best] + curve.std_mse[best] / np.sqrt(curve.folds)
    return int(np.flatnonzero(curve.mean_mse <= limit)[-1])


def fit_arc_tree(
    X: pl.DataFrame,
    y: np.ndarray,
    sample_weight: np.ndarray,
    *,
    seed: int,
    one_se: bool = False,
    folds: int = 10,
) -> FittedTree:
    """Grow, cross-validate and prune one arc's tree. X has the FEATURES columns; y = weight."""
    y = np.asarray(y, dtype=np.float64)
    w = np.asarray(sample_weight, dtype=np.float64)
    cats = category_orders(X, y, w)
    Xm = _matrix(X, cats)
    full = _tree(seed).fit(Xm, y, sample_weight=w)
    curve = _cv_curve(Xm, y, w, full, seed, folds)
    k = chosen_index(curve, one_se)
    model = _tree(seed, float(curve.alphas[k])).fit(Xm, y, sample_weight=w)
    w2 = np.bincount(model.apply(Xm), weights=w**2, minlength=model.tree_.node_count)
    return FittedTree(model, cats, feature_ranges(X), curve, k, one_se, int(y.size), w2)


def feature_ranges(X: pl.DataFrame) -> dict[str, tuple[float, float]]:
    """Per numeric feature of X: its min and max as float32 (as the trees compare them)."""
    x32 = {f: X[f].cast(pl.Float32).to_numpy().astype(np.float64) for f in NUMERIC}
    return {f: (float(v.min()), float(v.max())) for f, v in x32.items()}


# ------------------------------------------------------------------------- export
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
    row["rule"] = _rule(row)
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


def tree_file(dp: DataPaths, arc: int) -> Path:
    return dp.trees / f"arc-{arc}.json"


def fit_all(
    training: pl.DataFrame, *, one_se: bool, seed: int, folds: int
) -> dict[int, FittedTree]:
    """A fitted tree per arc of the training set (the output of sql/training_set.sql).

    The per-arc fits go through joblib: in this process by default, on a Dask cluster's
    workers under ``joblib.parallel_backend("dask")`` (pipeline.wiring.cluster.train_on_cluster).
    """
    groups = [(int(arc), g) for (arc,), g in training.group_by("arc", maintain_order=True)]
    trees = joblib.Parallel()(
        joblib.delayed(fit_arc_tree)(
            g.select(FEATURES),
            g["weight"].to_numpy(),
            g["sample_weight"].to_numpy(),
            seed=seed,
            one_se=one_se,
            folds=folds,
        )
        for _, g in groups
    )
    return {arc: t for (arc, _), t in zip(groups, trees, strict=True)}


# ------------------------------------------------------------------------- pooled priors
GROUP_LEVELS = ("corridor", "type", "global")


def group_key(arc: Arc, level: str) -> str:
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


def _ratio_spread(
    ratio: np.ndarray, arc: np.ndarray, w: np.ndarray, min_events: int
) -> tuple[float, float, float]:
    """(sigma^2, tau^2, center) of weight ratios: within arcs, between the arcs' means and
    their median (method of moments, over arcs with at least MIN_LEAF events; tau^2 from
    min_events and center 1 if it cannot be)."""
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


def fit_group(events: pl.DataFrame, level: str, key: str, settings: TrainingSettings) -> GroupPrior:
    """The tree of one group's events (ARC_SPECIFIC features left out) and its ratio spread."""
    X = group_view(events.select(FEATURES))
    y = events["weight"].to_numpy().astype(np.float64)
    w = events["sample_weight"].to_numpy().astype(np.float64)
    tree = fit_arc_tree(X, y, w, seed=settings.seed, one_se=settings.one_se, folds=settings.folds)
    # queries are clamped to the group's ranges: those of its events, not of the held constants
    tree = replace(tree, ranges=feature_ranges(events))
    ratio = y / tree.predict(X)
    sigma2, tau2, center = _ratio_spread(ratio, events["arc"].to_numpy(), w, settings.min_events)
    rows = open_end_rows(tree, X, w, events["trace"].to_numpy())
    return GroupPrior(level, key, tree, sigma2, tau2, sigma2 / tau2, center, rows)


Span = tuple[float | None, float | None]  # (lo, hi] along ct_s; None: unbounded
Days = frozenset[Any]  # day_of_week codes
Extent = tuple[Span, Days]  # where a node's events are: along ct_s, and their days


def node_extents(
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
    """Leaf rows of a tree whose leaves answer only where their events are (_extent_rows)."""
    return _extent_rows(fitted, X, w, runs)[0]


def _extent_rows(
    fitted: FittedTree, X: pl.DataFrame, w: np.ndarray, runs: np.ndarray
) -> tuple[list[dict[str, Any]], Any]:
    """Leaf rows of a tree (trained on X, w; each event's run in ``runs``) whose leaves answer
    only where their events are (``node_extents``); elsewhere in a leaf's region the deepest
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
    extents, parent, on_path = node_extents(fitted, X, runs)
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
                    row["rule"], row["node"] = _rule(row), node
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
    found, on_path = _extent_rows(tree, X, w, runs)
    rows = dict(enumerate(found))
    nowhere = np.zeros(X.height, dtype=bool)  # an ancestor's part: no cell events of its own
    inside = {i: in_row(r, X) if r["by_leaf"] else nowhere for i, r in rows.items()}
    held = {i: on_path[:, r["node"]].toarray().ravel() > 0 for i, r in rows.items()}
    return rows, inside, held


def _rule(row: dict[str, Any]) -> str:
    """A leaf row's conditions as text (the form of _leaf_row's rule)."""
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
    out["rule"] = _rule(out)  # each bound once, not both rows' texts side by side
    return out


# Features whose effect on a weight goes through the arc's own geometry, so that a group's arcs
# do not share it: a prior arc id means different turns on different arcs, and the speed scales
# an arc's turn and door time against its length (weight = 1 + fixed time x speed / length). In
# a group tree they only tell runs apart: a run crosses several of the group's arcs at one speed,
# so a split on speed isolates a few runs and lends their situation (a quiet Saturday) to no
# query or to the wrong one. An arc's own tree still splits on both.
ARC_SPECIFIC = {"prior_arc": -1, "speed_cm_s": 0.0}  # held at these values in group trees


def group_view(X: pl.DataFrame) -> pl.DataFrame:
    """X (the FEATURES columns) as a group tree sees it: ARC_SPECIFIC features held constant."""
    return X.with_columns(pl.lit(v, dtype=X[f].dtype).alias(f) for f, v in ARC_SPECIFIC.items())


def pooled_rows(
    arc: int, own: pl.DataFrame, tree: FittedTree | None, prior: GroupPrior
) -> list[dict[str, Any]]:
    """Leaf rows of an arc shrunk toward its group: one per (own leaf, group leaf) cell.

    The own rows are the arc's tree's leaves, each answering only where its events are
    (extent_rows; elsewhere an ancestor answers, and the arc's factor there is the ancestor's).
    In the cell of own row l and group leaf j the weight is (n w + k p) / (n + k): n, w = the
    sample weight and mean of the arc's events in the cell, k = the group's prior strength, p =
    the group leaf's weight times the arc's factor in l (its mean ratio to the group tree there,
    shrunk toward the group's center, its typical arc's ratio, with the same k). An arc without
    a tree of its own is one leaf l.
    """
    X = own.select(FEATURES)
    y = own["weight"].to_numpy().astype(np.float64)
    w = own["sample_weight"].to_numpy().astype(np.float64)
    g_tree = prior.tree
    g_rows = {int(r["leaf"]): r for r in prior.rows}
    g_idx = np.full(own.height, -1, dtype=np.int64)
    g_val = np.ones(own.height)
    for j, gr in g_rows.items():  # the rows partition the situations (the arc's events among them)
        hit = in_row(gr, group_view(X))
        g_idx[hit], g_val[hit] = j, gr["weight"]
    ratio = y / g_val
    l_rows, in_ls, at_ls = _own_cells(X, w, own["trace"].to_numpy(), tree)
    # queries are clamped to the group's range, which holds the arc's own: a crowd the group saw
    # at hours the arc was never traversed is still lent to it
    ranges = g_tree.ranges
    k, width = prior.strength, len(g_rows)
    rows: list[dict[str, Any]] = []
    for node, lr in sorted(l_rows.items()):
        in_l, at_l = in_ls[node], at_ls[node]
        n_l = float(w[at_l].sum())
        factor = (float((ratio * w)[at_l].sum()) + k * prior.center) / (n_l + k)
        var_f = prior.within_var / (n_l + k)
        for j, gr in sorted(g_rows.items()):
            cond = _intersect(lr, gr)
            if cond is None:
                continue
            cell = in_l & (g_idx == j)
            n = float(w[cell].sum())
            mean = float((w * y)[cell].sum()) / n if n > 0 else 0.0
            p = factor * gr["weight"]
            value = (n * mean + k * p) / (n + k)
            std = lr["std"] if lr["std"] is not None else factor * gr["std"]
            se_own = std / float(np.sqrt(max(n, 1.0)))
            se_p = float(np.sqrt(factor**2 * gr["se"] ** 2 + gr["weight"] ** 2 * var_f))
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
            key = group_key(world.arcs[arc], level)
            members = [a for a in sorted(world.arcs) if group_key(world.arcs[a], level) == key]
            others = sum(counts.get(a, 0) for a in members if a != arc)
            if others < settings.min_events:
                continue
            if (level, key) not in fitted:
                group = known.filter(pl.col("arc").is_in(members))
                fitted[(level, key)] = fit_group(group, level, key, settings)
            out[arc] = fitted[(level, key)]
            break
    return out


@dataclass(frozen=True)
class Trained:
    """A lookup fitted in memory: its leaf table, the arcs' own trees and the group priors."""

    table: pa.Table
    trees: dict[int, FittedTree]
    priors: dict[int, GroupPrior]
    settings: TrainingSettings

    def lookup(self, origin: str = "<in memory>") -> costs.CostLookup:
        return costs.CostLookup(self.table, origin, self.settings)


def fit_lookup(events: pl.DataFrame, world: World | None, settings: TrainingSettings) -> Trained:
    """Trees of the arcs with at least ``min_events`` events, and (prior pooled, with a world)
    every arc of ``world`` shrunk toward its group (module docstring). ``events``:
    sql/training_set.sql rows of every arc (``min_events`` = 1)."""
    n = events.group_by("arc").len()
    dense = set(n.filter(pl.col("len") >= settings.min_events)["arc"].to_list())
    training = events.filter(pl.col("arc").is_in(sorted(dense)))
    trees = fit_all(training, one_se=settings.one_se, seed=settings.seed, folds=settings.folds)
    priors: dict[int, GroupPrior] = {}
    if settings.prior == "pooled" and world is not None:
        priors = group_priors(events, world, settings)
    rows = [r for arc, f in sorted(trees.items()) if arc not in priors for r in leaf_rows(arc, f)]
    for arc, prior in sorted(priors.items()):
        own = events.filter(pl.col("arc") == arc)
        rows += pooled_rows(arc, own, trees.get(arc), prior)
    rows.sort(key=lambda r: (int(r["arc"]), int(r["leaf"])))
    table = pa.Table.from_pylist(rows, schema=costs.leaf_schema())
    return Trained(table, trees, priors, settings)


def train_all(
    dp: DataPaths,
    min_events: int = 25,
    one_se: bool = False,
    half_life_days: float | None = None,
    seed: int = 0,
    folds: int = 10,
    prior: str = "pooled",
    world: World | None = None,
    run_query: Callable[..., pl.DataFrame] = db.query,
) -> TrainResult:
    """Fit every arc with at least ``min_events`` traversals (and with the pooled prior every
    arc of the world, default: the dataset's); write the lookup with its settings, and the tree
    files. Without a world (events but no ingested traces) the prior is flat, and recorded so.

    The training queries read the compacted layer through ``run_query(dp, name, **params)``
    (pipeline.formats.db.query here; a cluster runs them on a worker).
    """
    events = run_query(dp, "training_set", min_events=1, half_life_days=half_life_days)
    counts = run_query(dp, "arc_events", min_events=min_events)
    if prior == "pooled" and world is None and dp.traces.is_dir() and events.height:
        world = dataset_world(dp)
    if world is None:
        prior = "flat"
    settings = TrainingSettings(min_events, one_se, half_life_days, seed, folds, prior)
    trained = fit_lookup(events, world, settings)
    fitted = trained.trees
    costs.write_lookup(trained.table, dp.costs, dp.models / "costs.json", settings)
    files = [dp.costs, dp.models / "costs.json"]
    for arc, f in fitted.items():
        files.append(tree_file(dp, arc))
        write_json(files[-1], tree_doc(arc, f, seed, folds))
    keep = {p.name for p in files}
    for stale in dp.trees.glob("arc-*.json"):  # trees of arcs that lost theirs
        if stale.name not in keep:
            stale.unlink()
    ev = np.array([f.events for f in fitted.values()]) if fitted else np.zeros(1, dtype=int)
    pooled = {
        lv: sum(p.level == lv for a, p in trained.priors.items() if a not in fitted)
        for lv in GROUP_LEVELS
    }
    return TrainResult(
        arcs_with_trees=len(fitted),
        arcs_left_out=tuple(int(a) for a in counts.filter(~pl.col("kept"))["arc"]),
        arcs_pooled=pooled,
        mean_nodes=float(np.mean([f.n_nodes for f in fitted.values()])) if fitted else 0.0,
        mean_leaves=float(np.mean([f.n_leaves for f in fitted.values()])) if fitted else 0.0,
        events_min=int(ev.min()),
        events_mean=float(ev.mean()),
        events_max=int(ev.max()),
        files=tuple(files),
    )
