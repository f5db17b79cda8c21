"""Situation matters: held-out traversals predicted by the trees, the lookup, the per-arc mean
and the per-arc hour-of-week mean."""

from __future__ import annotations

import math
from dataclasses import replace
from datetime import datetime, timedelta
from typing import Any

import numpy as np
import polars as pl

from pipeline.model import costs
from pipeline.model.costs import FEATURES, CostLookup, Situation, TrainingSettings
from pipeline.model.world import World
from pipeline.stages.train import fit_all, fit_lookup
from pipeline.studies.learning.baselines import arc_means, hour_of_week_means


def split_traces(traces: list[str], holdout: float, seed: int) -> tuple[list[str], list[str]]:
    """A seeded split of trace ids into (train, held out)."""
    order = np.random.default_rng(seed).permutation(len(traces))
    n_out = max(1, round(len(traces) * holdout))
    held = sorted(traces[i] for i in order[:n_out])
    return sorted(set(traces) - set(held)), held


def _errors(pred: np.ndarray, y: np.ndarray) -> dict[str, float]:
    err = pred - y
    return {
        "mae": round(float(np.mean(np.abs(err))), 4),
        "rmse": round(float(np.sqrt(np.mean(err**2))), 4),
        "median_relative_error": round(float(np.median(np.abs(err) / y)), 4),
    }


def heldout_errors(
    training: pl.DataFrame,
    world: World,
    holdout: float = 0.2,
    seed: int = 0,
    folds: int = 10,
    settings: TrainingSettings | None = None,
) -> dict[str, Any]:
    """Errors on held-out traces' traversals: trees vs per-arc mean vs per-arc hour-of-week mean,
    and (with ``settings``) the lookup those settings train on the same traces (``lookup``:
    trees shrunk toward their groups).

    ``training``: sql/training_set.sql rows of every arc; arcs compared are those with a tree
    (at least ``min_events`` events in all traces), fitted on the training traces; weights compare as absolute error (MAE), squared (RMSE) and
    relative to the true weight (median).
    """
    fit_on, held = split_traces(sorted(training["trace"].unique().to_list()), holdout, seed)
    every = training.filter(pl.col("trace").is_in(fit_on))
    min_events = settings.min_events if settings else 1
    dense = training.filter(pl.len().over("arc") >= min_events)["arc"].unique().to_list()
    train = every.filter(pl.col("arc").is_in(dense))  # trees of the arcs that have one
    test = training.filter(pl.col("trace").is_in(held))
    fitted = fit_all(train, one_se=False, seed=seed, folds=folds)
    test = test.filter(pl.col("arc").is_in(list(fitted)))
    means = arc_means(train)
    how = hour_of_week_means(train)
    test = test.with_columns(how=pl.col("day_of_week") * 24 + pl.col("ct_s") // 3600).join(
        how, on=["arc", "how"], how="left"
    )
    tree_pred = np.empty(test.height)
    for (arc,), g in test.with_row_index("i").group_by("arc", maintain_order=True):
        tree_pred[g["i"].to_numpy()] = fitted[int(arc)].predict(g.select(FEATURES))
    y = test["weight"].to_numpy()
    mean_pred = np.array([means[a] for a in test["arc"].to_list()])
    how_pred = np.where(
        test["how_mean"].is_null().to_numpy(), mean_pred, test["how_mean"].fill_null(0.0).to_numpy()
    )
    out: dict[str, Any] = {
        "train_traces": len(fit_on),
        "heldout_traces": len(held),
        "heldout_traversals": int(test.height),
        "arcs": len(fitted),
    }
    preds: tuple[tuple[str, np.ndarray], ...] = (
        ("trees", tree_pred),
        ("arc_mean", mean_pred),
        ("hour_of_week_mean", how_pred),
    )
    if settings is not None:
        lookup = fit_lookup(every, world, replace(settings, folds=folds, seed=seed)).lookup()
        preds += (("lookup", _lookup_predictions(lookup, test)),)
    for name, pred in preds:
        out[name] = _errors(pred, y)
    kind = np.array([world.arcs[a].type for a in test["arc"].to_list()])
    out["by_arc_type"] = {
        t: {
            "traversals": int((kind == t).sum()),
            **{n: _errors(p[kind == t], y[kind == t]) for n, p in preds},
        }
        for t in sorted(set(kind.tolist()))
    }
    base = out["arc_mean"]["rmse"]
    out["rmse_reduction_vs_arc_mean"] = round(1 - out["trees"]["rmse"] / base, 4) if base else 0
    if "lookup" in out:
        out["lookup_rmse_reduction_vs_arc_mean"] = (
            round(1 - out["lookup"]["rmse"] / base, 4) if base else 0
        )
    return out


def _lookup_predictions(lookup: CostLookup, rows: pl.DataFrame) -> np.ndarray:
    """The lookup's weight for each event row, in its own situation (``lookup.weights(s,
    [arc])``: the arc's value in ``weight_array``, or the default weight with no rows or no
    leaf; read from the array, without a result for every arc per row)."""
    out = np.empty(rows.height)
    cols = ("arc", "year", "month", "date", "ct_s", "speed_cm_s", "prior_arc", "goal")
    index = lookup.arc_index
    for i, (arc, y, m, d, ct, speed, prior, goal) in enumerate(rows.select(cols).iter_rows()):
        j = index.get(int(arc))
        if j is None:
            out[i] = costs.DEFAULT_WEIGHT
            continue
        when = datetime(int(y), int(m), int(d)) + timedelta(seconds=int(ct))
        w = float(lookup.weight_array(Situation(when, float(speed), int(prior), str(goal)))[0][j])
        out[i] = costs.DEFAULT_WEIGHT if math.isnan(w) else w
    return out
