"""The per-arc tree: grown, cross-validated and pruned (paper section 4), categorical features
coded by rank (``category_orders``), the CV path computed without refitting per alpha."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import joblib
import numpy as np
import polars as pl
from sklearn.model_selection import KFold
from sklearn.tree import DecisionTreeRegressor

from pipeline.model import costs
from pipeline.model.costs import CATEGORICAL, FEATURES, NUMERIC, Situation, TrainingSettings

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


def category_orders(X: pl.DataFrame, y: np.ndarray, w: np.ndarray) -> dict[str, list[Any]]:
    """Per categorical feature, its categories sorted by weighted mean y (ties by category).

    The trees split these rank codes as ordinal. For squared error, ordering a nominal feature's
    categories by mean response and splitting that order finds the best binary partition (Fisher
    1958; Breiman et al. 1984, sec. 9.4), with k-1 candidate splits instead of 2^(k-1)-1, and a
    leaf's condition is a set of categories (scikit-learn's DecisionTreeRegressor has no
    categorical splits). The order is computed once per arc, not per node: exact at the root, an
    approximation deeper down; the same order serves every CV fold (fitted on all of the arc's
    data, it makes the CV error slightly optimistic for category splits; it only steers the
    choice of tree size).
    """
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


def _collapse_alphas(model: DecisionTreeRegressor) -> tuple[np.ndarray, np.ndarray]:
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
    c, parent = _collapse_alphas(model)
    i0, i1 = _interval_index(alphas, c, parent)
    diff = np.zeros(alphas.size + 1)
    np.add.at(diff, i0, 1.0)
    np.add.at(diff, i1, -1.0)
    return np.cumsum(diff)[:-1].astype(np.int64)


def heldout_mse(
    model: DecisionTreeRegressor, alphas: np.ndarray, X: np.ndarray, y: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """Weighted MSE on (X, y, w) of the model's pruned subtree at each alpha (ascending)."""
    c, parent = _collapse_alphas(model)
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
    seed: int = TrainingSettings.seed,
    one_se: bool = TrainingSettings.one_se,
    folds: int = TrainingSettings.folds,
) -> FittedTree:
    """Grow, cross-validate and prune one arc's tree. X has the FEATURES columns; y = weight.

    Grown by reduction in squared error until nodes are small (S-PLUS ``tree`` defaults, as in
    the paper: no split of a node under MIN_SPLIT events, no child under MIN_LEAF) or pure, then
    pruned by K-fold cross-validation over its cost-complexity path: the subtree with the lowest
    mean CV error, or (``one_se``) the smallest within one standard error of it. Sample weight =
    support (times an optional age weight, see ``sql/training_set.sql``).
    """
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
