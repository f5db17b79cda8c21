"""A bag's events from its own arc model, scored against the independent writer's truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import trace_model
from pipeline.formats.rosbag import load_config, read_bag
from pipeline.stages.recover.events import recover_bag
from tests.independent.score import load_recovered, load_truth, score
from tests.stages.recover.conftest import bag_of


def test_the_events_match_the_writers_truth(warehouse: DataPaths) -> None:
    events, edge_arcs, _ = load_recovered(warehouse.root)
    fig = score(load_truth(warehouse.root.parent / "bags"), events, edge_arcs)
    assert fig["f1"] >= 0.97, fig
    assert fig["weight_error_median"] <= 0.05, fig
    assert fig["overlap_s"] == 0.0
    assert fig["too_fast_events"] == 0


def test_one_path_per_trace_in_time_order(warehouse: DataPaths) -> None:
    for part in sorted(warehouse.events.glob("trace=*")):
        ev = tables.read_partition("events", warehouse.events, part.name.removeprefix("trace="))
        lo, hi = ev["entry_ns"].to_numpy(), ev["exit_ns"].to_numpy()
        assert (hi >= lo).all()
        assert (lo[1:] >= hi[:-1]).all()  # each traversal ends before the next begins
        # the prior arc is the arc driven before; the steps bracket the times
        assert ev["prior_arc"].to_list()[1:] == ev["arc"].to_list()[:-1]
        assert (ev["entry_step"] <= ev["exit_step"]).all()
        assert np.allclose(ev["duration_s"].to_numpy(), (hi - lo) / 1e9)


def test_weights_are_time_over_nominal_time(warehouse: DataPaths) -> None:
    ev = pl.concat(
        tables.read_partition("events", warehouse.events, p.name.removeprefix("trace="))
        for p in sorted(warehouse.events.glob("trace=*"))
    )
    assert (ev["kind"] == "traversal").all() and (ev["support"] == 1).all()
    assert (ev["weight"] > 0.5).all()  # nothing faster than twice the nominal 0.5 m/s


def test_a_bag_with_only_amcl_pose_gives_the_same_traversals(warehouse: DataPaths) -> None:
    trace = "run-0002"
    c = read_bag(bag_of(warehouse, trace), load_config(warehouse.root))
    world = trace_model(warehouse, trace).world
    steps = tables.read_partition("steps", warehouse.steps, trace)
    assert c.amcl is not None and len(c.amcl) == steps.height  # AMCL publishes both together
    ev, h = recover_bag(dataclasses.replace(c, clouds=None), steps, world, world.timezone)
    cloud = tables.read_partition("events", warehouse.events, trace)
    assert ev["arc"].to_list() == cloud["arc"].to_list()
    assert h["plausible"][0]
