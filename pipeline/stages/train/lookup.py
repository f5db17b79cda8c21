"""The cost lookup of a dataset: every arc's tree or pooled rows, and what a training run writes.

Arcs with at least ``min_events`` events get a tree of their own (``trees``); with the pooled
prior every arc of the world is shrunk toward its group (``pooling``). ``--prior flat`` is the
paper's: trees alone, other arcs weigh 1.0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa

from pipeline.model import costs
from pipeline.model.costs import TrainingSettings
from pipeline.model.world import World
from pipeline.stages.train.leaves import leaf_rows, tree_doc
from pipeline.stages.train.pooling import GROUP_LEVELS, GroupPrior, group_priors, pooled_rows
from pipeline.stages.train.trees import FittedTree, fit_all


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


@dataclass(frozen=True)
class TrainSummary:
    """Summary figures of one training run."""

    arcs_with_trees: int
    arcs_left_out: tuple[int, ...]
    arcs_pooled: dict[str, int]  # arcs without a tree answered by each group level
    mean_nodes: float
    mean_leaves: float
    events_min: int
    events_mean: float
    events_max: int


@dataclass(frozen=True)
class TrainResult(TrainSummary):
    """A training run's summary figures and the files it wrote."""

    files: tuple[Path, ...]


@dataclass(frozen=True)
class TrainOutput:
    """What a training run writes: the lookup's leaf table with the settings it was trained
    with, and per arc with a tree of its own the content of its tree file (``tree_doc``)."""

    table: pa.Table
    settings: TrainingSettings
    trees: dict[int, dict[str, Any]]
    summary: TrainSummary


def train_all(
    events: pl.DataFrame,
    counts: pl.DataFrame,
    world: World | None,
    settings: TrainingSettings,
) -> TrainOutput:
    """Fit every arc with at least ``min_events`` traversals (and with the pooled prior every
    arc of ``world``). ``events``: sql/training_set.sql rows of every arc (``min_events`` = 1);
    ``counts``: sql/arc_events.sql with the settings' ``min_events``. Without a world the prior
    is flat, and the returned settings say so."""
    if world is None:
        settings = replace(settings, prior="flat")
    trained = fit_lookup(events, world, settings)
    fitted = trained.trees
    docs = {arc: tree_doc(arc, f, settings.seed, settings.folds) for arc, f in fitted.items()}
    ev = np.array([f.events for f in fitted.values()]) if fitted else np.zeros(1, dtype=int)
    pooled = {
        lv: sum(p.level == lv for a, p in trained.priors.items() if a not in fitted)
        for lv in GROUP_LEVELS
    }
    summary = TrainSummary(
        arcs_with_trees=len(fitted),
        arcs_left_out=tuple(int(a) for a in counts.filter(~pl.col("kept"))["arc"]),
        arcs_pooled=pooled,
        mean_nodes=float(np.mean([f.n_nodes for f in fitted.values()])) if fitted else 0.0,
        mean_leaves=float(np.mean([f.n_leaves for f in fitted.values()])) if fitted else 0.0,
        events_min=int(ev.min()),
        events_mean=float(ev.mean()),
        events_max=int(ev.max()),
    )
    return TrainOutput(trained.table, settings, docs, summary)
