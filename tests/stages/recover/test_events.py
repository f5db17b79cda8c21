"""A bag's events from its own arc model, scored against the independent writer's truth."""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from tests.independent.score import load_recovered, load_truth, score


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
