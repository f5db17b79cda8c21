"""Pooled priors with a slowdown on some of a group's arcs only: cell factors, goal held.

A rare window (Tue/Thu 14:00-16:00, x3) on two of corridor A's five arcs, a few events of each
inside it among ~300; every run drives toward one of many goals. Trained through the real
stages (staging partitions, compaction, training set, train_stage) on wean-lobby.
"""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np
import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact, db
from pipeline.model.costs import FEATURES, CostLookup, Situation, TrainingSettings
from pipeline.stages.train import fit_lookup
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le

CORRIDOR = (1, 2, 3, 4, 5)
SLOWED = (2, 3)
WINDOW = (14 * 3600, 16 * 3600)
DAYS = (1, 3)  # Tuesday, Thursday (Python weekday)
START = datetime(2025, 3, 3)  # a Monday
NEW = TrainingSettings(min_events=25)
OLD = TrainingSettings(min_events=25, cell_factors=False, group_goal=True)  # before these two


def _slowed(arc: int, when: datetime) -> bool:
    ct = when.hour * 3600 + when.minute * 60
    return arc in SLOWED and when.weekday() in DAYS and WINDOW[0] <= ct < WINDOW[1]


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """Runs of an hour each over three weeks (08:00-17:00), each toward one goal node (of
    many), crossing three of the corridor's arcs; the events staged per run and compacted."""
    rng = np.random.default_rng(24)
    w = le.world()
    goals = sorted(w.nodes)
    rows = []
    for run in range(500):
        day, hour = int(rng.integers(21)), int(rng.integers(8, 17))
        goal = str(rng.choice(goals))
        for arc in rng.choice(CORRIDOR, size=3, replace=False):
            when = START + timedelta(days=day, hours=hour, minutes=int(rng.integers(60)))
            weight = (3.0 if _slowed(int(arc), when) else 1.0) * float(rng.lognormal(0.0, 0.03))
            row = le._row(w, int(arc), weight, when, rng, [-1], "traversal")
            rows.append({**row, "goal": goal, "trace": f"run{run:03d}"})
    df = pl.DataFrame(rows).sort("entry_ns")
    dp = DataPaths(tmp_path_factory.mktemp("cells"))
    names = tables.schema("events").names
    for (trace,), part in df.group_by("trace", maintain_order=True):
        part = part.with_columns(event=pl.int_range(part.height, dtype=pl.Int32))
        tables.write_partition("events", dp.events, str(trace), part.select(names))
    compact.compact(dp)
    return dp


def _lookup(dp: DataPaths, settings: TrainingSettings) -> CostLookup:
    train_stage(dp, settings, world=le.world())
    lookup = CostLookup.load(dp.costs)
    assert lookup.settings == settings
    return lookup


INSIDE = [datetime(2025, 3, 4, 15, 0), datetime(2025, 3, 13, 14, 30), datetime(2025, 3, 18, 15, 45)]
OUTSIDE = [datetime(2025, 3, 4, 11, 0), datetime(2025, 3, 5, 15, 0), datetime(2025, 3, 13, 16, 30)]


def _weights(lookup: CostLookup, when: list[datetime]) -> np.ndarray:
    """(situations, arcs of CORRIDOR) weights, goal and prior arc unknown."""
    return np.array(
        [
            [lookup.weights(Situation(t, 35.0), list(CORRIDOR)).weights[a] for a in CORRIDOR]
            for t in when
        ]
    )


def test_an_arc_keeps_a_slowdown_its_group_mates_do_not_share(root: DataPaths) -> None:
    events = db.query(root, "training_set", min_events=1, half_life_days=None)
    inside = events.filter(
        pl.col("day_of_week").is_in([d + 1 for d in DAYS])
        & (pl.col("ct_s") >= WINDOW[0])
        & (pl.col("ct_s") < WINDOW[1])
    )
    own = dict(inside.group_by("arc").agg(pl.col("weight").mean()).iter_rows())
    counts = dict(inside.group_by("arc").len().iter_rows())
    total = dict(events.group_by("arc").len().iter_rows())
    assert all(3 <= counts[a] <= total[a] / 10 for a in SLOWED)  # rare: a few of the arc's events
    slowed = [CORRIDOR.index(a) for a in SLOWED]
    mates = [i for i, a in enumerate(CORRIDOR) if a not in SLOWED]
    lookup = _lookup(root, NEW)
    new = _weights(lookup, INSIDE)
    old = _weights(_lookup(root, OLD), INSIDE)
    want = np.array([own[a] for a in SLOWED])
    # each slowed arc reaches at least 2/3 of its own events' slowdown inside the window, and
    # closer to it than the prior without cell factors, which shrinks it toward the group
    assert (new[:, slowed] - 1 >= (want - 1) * 2 / 3).all(), new
    assert (np.abs(new[:, slowed] - want) < np.abs(old[:, slowed] - want)).all(), (new, old)
    # its group-mates, never slowed, are not lent the slowdown
    assert (new[:, mates] < 1.0 + (want.min() - 1) / 3).all(), new
    outside = _weights(lookup, OUTSIDE)
    assert (outside < 1.0 + (want.min() - 1) / 3).all(), outside


def test_group_trees_hold_the_goal_unless_asked(root: DataPaths) -> None:
    """A goal tells a group's arcs apart: by default no group tree splits on it."""
    events = db.query(root, "training_set", min_events=1, half_life_days=None)
    for group_goal in (False, True):
        settings = TrainingSettings(min_events=25, group_goal=group_goal)
        prior = fit_lookup(events, le.world(), settings).priors[CORRIDOR[0]]
        t = prior.tree.model.tree_
        split_on = {FEATURES[f] for f in t.feature if f >= 0}
        assert ("goal" in prior.held) is not group_goal
        assert "goal" not in split_on or group_goal, split_on
        assert {"ct_s", "day_of_week"} <= split_on  # the window, either way
