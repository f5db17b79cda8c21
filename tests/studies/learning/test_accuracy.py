"""Held-out errors on real traces."""

from __future__ import annotations

from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.studies.learning.accuracy import heldout_errors, split_traces


def test_heldout_split_and_errors(trained: DataPaths) -> None:
    training = db.query(trained, "training_set", min_events=5, half_life_days=None)
    fit_on, held = split_traces(sorted(training["trace"].unique().to_list()), 0.34, seed=1)
    assert set(fit_on).isdisjoint(held) and len(held) == 2
    got = heldout_errors(training, dataset_world(trained), holdout=0.34, seed=1, folds=3)
    assert got["heldout_traversals"] > 0
    for name in ("trees", "arc_mean", "hour_of_week_mean"):
        assert got[name]["mae"] > 0 and got[name]["rmse"] >= got[name]["mae"]
    assert set(got["by_arc_type"]) <= {"corridor", "door", "lobby", "room"}
