"""Recovery health: overlap, speeds and the moving time explained."""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.db import connect
from pipeline.model.world import Arc
from pipeline.stages.recover.health import explained, overlap, trace_health

S = 1_000_000_000


def test_overlap_counts_time_on_two_arcs_at_once() -> None:
    lo = np.array([0, 10, 12, 30]) * S
    hi = np.array([10, 15, 20, 31]) * S
    got, n = overlap(lo, hi)
    assert got == 3.0 and n == 2  # [12, 15] twice; touching at 10 is no overlap


def test_explained_share_is_moving_time_inside_events() -> None:
    move_lo, move_hi = np.array([0, 20]) * S, np.array([10, 30]) * S
    moving, share = explained(move_lo, move_hi, np.array([5, 8]) * S, np.array([9, 25]) * S)
    assert moving == 20.0 and share == (4 + 1 + 5) / 20  # [5, 10] and [20, 25], once each


def test_an_implausible_trace_says_why() -> None:
    ev = pl.DataFrame(
        {
            "kind": ["traversal"] * 2,
            "arc": [1, 2],
            "entry_ns": [0, 5 * S],
            "exit_ns": [10 * S, int(5.5 * S)],
        }
    )
    arcs = {1: Arc(1, "a", "b", "corridor", "c", 5.0), 2: Arc(2, "b", "c", "corridor", "c", 4.0)}
    h = trace_health("arcs", ev, arcs, 0.5, np.array([0]), np.array([40 * S]))
    row = h.row(0, named=True)
    assert not row["plausible"]
    assert row["overlap_s"] == 0.5 and row["n_too_fast"] == 1
    assert "overlapping" in row["warning"] and "faster" in row["warning"]
    assert "explain 25%" in row["warning"]


def test_every_bag_has_a_plausible_health_row(warehouse: DataPaths) -> None:
    con = connect(warehouse)
    try:
        got = con.sql(
            "select trace, method, plausible, overlap_s, n_too_fast, explained_share "
            "from health order by trace"
        ).pl()
    finally:
        con.close()
    traces = sorted(p.name.removeprefix("trace=") for p in warehouse.traces.glob("trace=*"))
    assert got["trace"].to_list() == traces
    assert (got["method"] == "arcs").all() and got["plausible"].all()
    assert (got["overlap_s"] == 0).all() and (got["n_too_fast"] == 0).all()
    assert (got["explained_share"] > 0.9).all()
    one = tables.read_partition("health", warehouse.health, traces[0])
    assert one.height == 1


def test_a_node_passage_between_two_arcs_that_meet_is_explained() -> None:
    arcs = {
        1: Arc(1, "a", "b", "corridor", "c", 5.0),
        2: Arc(2, "b", "c", "corridor", "c", 5.0),
        3: Arc(3, "d", "e", "corridor", "c", 5.0),
    }
    ev = pl.DataFrame(
        {
            "kind": ["traversal"] * 3,
            "arc": [1, 2, 3],
            "entry_ns": [0, 12 * S, 30 * S],
            "exit_ns": [10 * S, 22 * S, 40 * S],
        }
    )
    h = trace_health("cells", ev, arcs, 0.5, np.array([0]), np.array([40 * S])).row(0, named=True)
    assert h["explained_share"] == 32 / 40  # [10, 12] at node b, not [22, 30]: 2 and 3 never meet
