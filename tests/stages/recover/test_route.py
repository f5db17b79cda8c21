"""The route server's feedback: read from the bag, checked against the cloud's recovery, and
as evidence."""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import trace_model
from pipeline.model.arcs import arc_model
from pipeline.stages.recover.route import agreement, edge_arcs, read_feedback, step_mask
from pipeline.stages.recover.stage import bag_events
from tests.stages.recover.conftest import bag_of, truth_of


def test_feedback_names_the_edges_the_writer_drove(warehouse: DataPaths) -> None:
    truth = truth_of(warehouse)["run-0000"]
    fb = read_feedback(bag_of(warehouse, "run-0000"))
    assert fb is not None and len(fb) > len(truth)
    assert set(fb.edge.tolist()) == {t["edge"] for t in truth}
    assert np.all(np.diff(fb.t_ns) >= 0)


def test_the_cloud_recovery_agrees_with_the_route_server(warehouse: DataPaths) -> None:
    h = pl.concat(
        tables.read_partition("health", warehouse.health, p.name.removeprefix("trace="))
        for p in sorted(warehouse.health.glob("trace=*"))
    )
    assert (h["route_agreement"] >= 0.95).all()
    world = trace_model(warehouse, "run-0000").world
    ev = tables.read_partition("events", warehouse.events, "run-0000")
    wrong = ev.with_columns(pl.col("arc").shift(1, fill_value=-1))  # every arc one late
    assert agreement(wrong, world, read_feedback(bag_of(warehouse, "run-0000"))) < 0.5
    assert np.isnan(agreement(ev, world, None))


def test_route_evidence_keeps_the_path_on_the_tracked_edge(warehouse: DataPaths) -> None:
    trace = "run-0001"
    world = trace_model(warehouse, trace).world
    steps = tables.read_partition("steps", warehouse.steps, trace)
    fb = read_feedback(bag_of(warehouse, trace))
    assert fb is not None
    ptr, arcs = step_mask(arc_model(world), world, fb, steps["t_ns"].to_numpy())
    assert ptr.size == steps.height + 1 and arcs.size > 0
    by_edge = edge_arcs(world)
    assert all(len(v) == 1 for v in by_edge.values())  # no split edges on this graph
    ev, h = bag_events(
        bag_of(warehouse, trace), warehouse.root, steps, world, world.timezone, "route"
    )
    cloud = tables.read_partition("events", warehouse.events, trace)
    assert h["method"][0] == "arcs+route" and h["route_agreement"][0] == 1.0
    assert ev["arc"].to_list() == cloud["arc"].to_list()
