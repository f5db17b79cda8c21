"""Planners without trees (per-arc mean, per-arc hour-of-week mean) and the learned planners."""

from __future__ import annotations

from datetime import datetime

import polars as pl
import pyarrow as pa

from pipeline.model import costs
from pipeline.model.costs import CostLookup
from pipeline.model.planner import Planner
from pipeline.model.world import World
from pipeline.stages.train import FittedTree, leaf_rows


class StaticPlanner(Planner):
    """Plans with one fixed weight per arc, whatever the situation (the per-arc mean)."""

    def __init__(self, world: World, weights: dict[int, float]) -> None:
        super().__init__(world, None)
        self.fixed = {a: weights.get(a, costs.DEFAULT_WEIGHT) for a in world.arcs}

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        return self.fixed, {}


class HourOfWeekPlanner(Planner):
    """Plans with each arc's mean weight in the hour of the week (the per-arc mean where that
    hour has no event): a situation-dependent baseline without trees."""

    def __init__(self, world: World, training: pl.DataFrame) -> None:
        super().__init__(world, None)
        means = arc_means(training)
        self.fixed = {a: means.get(a, costs.DEFAULT_WEIGHT) for a in world.arcs}
        g = hour_of_week_means(training)
        self.by_hour: dict[int, dict[int, float]] = {}
        for arc, how, w in g.iter_rows():
            self.by_hour.setdefault(int(how), {})[int(arc)] = float(w)
        self._merged: dict[int, dict[int, float]] = {}

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        how = ((when.weekday() + 1) % 7) * 24 + when.hour  # day_of_week 0 = Sunday
        got = self._merged.get(how)
        if got is None:  # asked once per prior arc a plan reaches: merged once an hour
            got = self._merged[how] = {**self.fixed, **self.by_hour.get(how, {})}
        return got, {}


def _lookup_from(fitted: dict[int, FittedTree]) -> CostLookup:
    """The cost lookup of trees fitted in memory, without priors (the paper's flat 1.0)."""
    rows = [r for arc, f in sorted(fitted.items()) for r in leaf_rows(arc, f)]
    return CostLookup(pa.Table.from_pylist(rows, schema=costs.leaf_schema()), "<in memory>")


def hour_of_week_means(training: pl.DataFrame) -> pl.DataFrame:
    """Per (arc, hour of week = day_of_week x 24 + hour) the sample-weighted mean weight."""
    return (
        training.with_columns(how=pl.col("day_of_week") * 24 + pl.col("ct_s") // 3600)
        .group_by("arc", "how")
        .agg(
            (
                (pl.col("weight") * pl.col("sample_weight")).sum() / pl.col("sample_weight").sum()
            ).alias("how_mean")
        )
        .sort("arc", "how")
    )


def arc_means(training: pl.DataFrame) -> dict[int, float]:
    """Per-arc sample-weighted mean weight: the situation-independent cost."""
    g = training.group_by("arc").agg(
        ((pl.col("weight") * pl.col("sample_weight")).sum() / pl.col("sample_weight").sum()).alias(
            "w"
        )
    )
    return dict(zip(g["arc"].to_list(), g["w"].to_list(), strict=True))


def lookup_planners(
    world: World, lookup: CostLookup, trees: dict[int, FittedTree]
) -> dict[str, Planner]:
    """The learned planners: the arcs' own trees alone (the paper: 1.0 without a tree), and the
    lookup in its three modes."""
    return {
        "learned_flat": Planner(world, _lookup_from(trees)),
        "learned": Planner(world, lookup),
        "cautious": Planner(world, lookup, mode="cautious"),
        "explore": Planner(world, lookup, mode="explore"),
    }
