"""The true model and the oracle on real traces: schedule weights, the truth channel's parts."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import dataset_world
from pipeline.model import clock
from pipeline.model.datasets import RunSpec
from pipeline.model.world import World, load_world
from pipeline.stages.simulate import simulate_trace
from pipeline.studies.evaluate import all_true_events, true_events, truth_rows
from pipeline.studies.learning.truth import (
    OraclePlanner,
    active_rules,
    schedule_weights,
    true_model,
)
from pipeline.wiring.run import Settings, process_traces


def test_schedule_weights_follow_the_world() -> None:
    world = load_world("wean-lobby")
    lunch = schedule_weights(world, datetime(2024, 3, 6, 12, 15))  # a Wednesday
    sat = schedule_weights(world, datetime(2024, 3, 9, 12, 15))
    lobby = [a.id for a in world.arcs.values() if a.type == "lobby"]
    assert all(lunch[a] == 4.0 for a in lobby) and all(sat[a] == 1.0 for a in lobby)
    assert all(lunch[a] == 1.0 for a in world.arcs if a not in lobby)


def test_active_rules_are_rule_active_at_local_time() -> None:
    world = load_world("wean-lobby")
    start = clock.utc_ns(datetime(2024, 3, 8, 9, 59, 58), world.timezone)  # a Friday
    t_ns = start + np.arange(0, 4 * 86400, 997, dtype=np.int64) * 1_000_000_000
    got = active_rules(world, t_ns)
    want = [
        [r.active(clock.local_datetime(int(t), world.timezone)) for r in world.schedule]
        for t in t_ns
    ]
    assert got.tolist() == want and got.any() and not got.all()  # DST starts on the Sunday


def test_oracle_routes_around_the_lobby_at_lunch_only(trained: DataPaths) -> None:
    world = dataset_world(trained)
    truth = pl.concat(
        [
            true_events(trained, p.name.removeprefix("trace="))
            for p in sorted(trained.truth.glob("trace=*"))
        ]
    )
    assert pl.concat(all_true_events(trained)).equals(truth)  # compacted = staging
    model = true_model(world, truth_rows(trained), str(trained.root))
    assert model.fixed and all(w > 0.5 for w in model.weights(datetime(2024, 3, 6, 9)).values())
    oracle = OraclePlanner(world, model)
    lunch = oracle.plan("O1", "O4", datetime(2024, 3, 6, 12, 15)).arcs
    morning = oracle.plan("O1", "O4", datetime(2024, 3, 6, 9, 15)).arcs
    assert {50, 51, 52, 53} <= set(lunch) and 12 in morning


def _processed(root: Path, runs: list[RunSpec]) -> DataPaths:
    raw = root / "raw"
    for run in runs:
        simulate_trace(run, raw)
    dp = DataPaths(root)
    process_traces(dp, sorted(raw.glob("*.mcap")), Settings(), jobs=1, progress=False)
    return dp


def _clear_weights(world: World, truth: pl.DataFrame) -> dict[int, float]:
    """The earlier oracle's base: per-arc mean true weight of traversals while no schedule rule
    was slowing the arc (priced x the schedule's product, it slowed turns and junctions too)."""
    mid = ((truth["entry_ns"] + truth["exit_ns"]) // 2).to_list()
    clear = [
        schedule_weights(world, clock.local_datetime(t, world.timezone))[a] == 1.0
        for t, a in zip(mid, truth["arc"].to_list(), strict=True)
    ]
    g = (
        truth.filter(pl.Series(clear) & (pl.col("kind") == "traversal"))
        .group_by("arc")
        .agg(pl.col("weight").mean())
    )
    return dict(zip(g["arc"].to_list(), g["weight"].to_list(), strict=True))


def test_true_model_prices_a_crowded_arc_as_the_simulator_runs_it(tmp_path: Path) -> None:
    # the same runs (same seeds: the same true paths) at 08:00 and inside the lunch crowd
    def runs(start: datetime) -> list[RunSpec]:
        stops = [("O1", "O7", "O4"), ("O7", "O8", "O1"), ("O5", "O7", "O1")]
        return [
            RunSpec(f"t-{i}", "test", "wean-lobby", 100 + i, start, stops=stops[i % 3])
            for i in range(9)
        ]

    clear = _processed(tmp_path / "clear", runs(datetime(2024, 3, 6, 8)))
    crowd = _processed(tmp_path / "crowd", runs(datetime(2024, 3, 6, 11, 40)))
    world = dataset_world(clear)
    lunch = datetime(2024, 3, 6, 12, 15)
    crowded = [a for a, w in schedule_weights(world, lunch).items() if w > 1.0]
    model = true_model(world, truth_rows(clear), str(clear.root))  # learnt at 08:00 only
    seen = pl.concat(all_true_events(crowd)).filter(pl.col("kind") == "traversal")
    assert int(seen["exit_ns"].to_numpy().max()) < clock.utc_ns(
        datetime(2024, 3, 6, 13, 30), world.timezone
    )
    sim = seen.group_by("arc").agg(pl.col("weight").mean(), pl.len())
    sim = sim.filter(pl.col("arc").is_in(crowded))
    assert sim.height >= 4
    old = _clear_weights(world, pl.concat(all_true_events(clear)))
    new = model.weights(lunch)
    for arc, w, _ in sim.iter_rows():
        # same paths, only slower steps: the split model is the simulator's mean but for a
        # junction where an obstructed arc meets a crowded one (min of products), while the
        # whole clear weight x 4 also slows the turns and the junction cells
        assert new[arc] == pytest.approx(w, rel=0.01)
        assert old[arc] * 4.0 > w * 1.05
    at_eight = model.weights(datetime(2024, 3, 6, 8))
    assert {a: at_eight[a] for a in old} == pytest.approx(old, rel=1e-9)  # no rule: the mean
