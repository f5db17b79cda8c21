"""Traversals: state paths mapped to arcs, detours charged by the blame policy, paths merged."""

from __future__ import annotations

import itertools

import numpy as np
import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.model.pomdp import DIRS, Model, compile_world
from pipeline.model.world import load_world
from pipeline.stages.traversals import (
    Blame,
    CellRoutes,
    PathFound,
    Traversal,
    events_table,
    merge_paths,
    path_traversals,
)

SPEED = 40.0  # cm/s: one metre takes 2.5 s as expected
TURN_S = 3.0
STOP_S = 1.0


@pytest.fixture(scope="module")
def model() -> Model:
    return compile_world(load_world("wean-lobby"))


def walk(
    model: Model,
    nodes: list[str],
    detour: tuple[str, int] | None = None,
    goals: tuple[int, ...] = (),
) -> tuple[np.ndarray, pl.DataFrame]:
    """A state path visiting the nodes in order, one cell per step at the expected speed.

    ``detour=(node, k)``: on reaching node, first overshoot k cells straight on, turn around and
    come back (a missed turn). ``goals``: positions in ``nodes`` where a leg ends with a stop
    (STOP_S); the next step starts the next leg. Turns take TURN_S seconds. Returns states and
    a steps table.
    """
    routes = CellRoutes(model)
    cells: list[int] = [model.node_cell[nodes[0]]]
    stops_after: set[int] = set()  # cell positions followed by a leg's final stop
    for i, (a, b) in enumerate(itertools.pairwise(nodes)):
        seg = routes.route(model.node_cell[a], model.node_cell[b])
        cells.extend(seg[1:])
        if i + 1 in goals:
            stops_after.add(len(cells) - 1)
        if detour and b == detour[0]:
            here = cells[-1]
            h = int(
                np.flatnonzero(
                    (model.cell_xy[here] - model.cell_xy[cells[-2]] == DIRS).all(axis=1)
                )[0]
            )
            out = [here]
            for _ in range(detour[1]):
                out.append(int(model.nbr[out[-1], h]))
            cells.extend(out[1:] + out[-2::-1])
    states, dts, legs = [], [], []
    heading, leg = 0, 0
    for i, c in enumerate(cells):
        if i > 0:
            d = model.cell_xy[c] - model.cell_xy[cells[i - 1]]
            want = int(np.flatnonzero((d == DIRS).all(axis=1))[0])
            while heading != want:  # turn on the spot first
                heading = (heading + 1) % 4
                states.append(4 * cells[i - 1] + heading)
                dts.append(TURN_S)
                legs.append(leg)
            dts.append(100.0 / SPEED)
        else:
            dts.append(0.0)
        states.append(4 * c + heading)
        legs.append(leg)
        if i in stops_after:
            states.append(states[-1])
            dts.append(STOP_S)
            legs.append(leg)
            leg += 1
    n = len(states)
    t_ns = (np.cumsum(dts) * 1e9).astype(np.int64) + 1_709_546_400 * 10**9  # Mon 2024-03-04 10:00
    steps = pl.DataFrame(
        {
            "dt_s": dts,
            "commanded_speed_cm_s": [SPEED] * n,
            "leg": legs,
            "t_ns": t_ns,
            "goal": [nodes[-1]] * n,
        }
    )
    return np.array(states), steps


def start_turns_s(model: Model, states: np.ndarray, steps: pl.DataFrame) -> float:
    """Seconds turning on the start cell before the first move (charged to no arc)."""
    cells = model.state_cell[states]
    return float(steps["dt_s"].to_numpy()[1 : int(np.argmax(cells != cells[0]))].sum())


ROUTE = ["O1", "A1", "A2", "A3", "A4", "P1", "P3", "P2", "B0"]
ARCS = [60, 2, 3, 4, 50, 51, 52, 53]


def test_straight_route_gives_its_arcs_at_weight_about_one(model: Model) -> None:
    states, steps = walk(model, ROUTE)
    trs = path_traversals(model, CellRoutes(model), states, steps)
    assert [t.arc for t in trs] == ARCS
    assert [t.prior_arc for t in trs] == [-1, *ARCS[:-1]]
    ev = events_table(model, steps, merge_paths([PathFound(0, len(states) - 1, 1.0, trs)]))
    w = dict(zip(ev["arc"].to_list(), ev["weight"].to_list(), strict=True))
    assert w[3] == pytest.approx(1.0)  # a straight stretch between two straight junctions
    # turning at a junction costs time: shared between the arcs that meet there
    assert w[4] > 1.0 and w[50] > 1.0
    # all the time is charged but the turns at the start, before the first arc (3 here)
    assert start_turns_s(model, states, steps) == 3 * TURN_S
    assert ev["duration_s"].sum() == pytest.approx(float(steps["dt_s"].sum()) - 3 * TURN_S)


def test_a_legs_goal_stop_and_turn_around_are_charged_to_no_arc(model: Model) -> None:
    # leg 0 ends at the dead end O1 (a stop), leg 1 turns round there (2 turns) and goes back
    route = ["A2", "A1", "O1", "A1", "A2"]
    states, steps = walk(model, route, goals=(2,))
    assert steps["leg"].to_list()[-1] == 1
    trs = path_traversals(model, CellRoutes(model), states, steps)
    assert [t.arc for t in trs] == [2, 60, 60, 2]
    ev = events_table(model, steps, merge_paths([PathFound(0, len(states) - 1, 1.0, trs)]))
    # the dead-end arc: its 3 m and its share of the turn at A1 in the same leg, nothing of O1's
    a1 = model.state_cell[states] == model.node_cell["A1"]
    dt, legs = steps["dt_s"].to_numpy(), steps["leg"].to_numpy()
    share = 7.5 / (20.0 + 7.5)  # expected times: arc 60 is 3 m, arc 2 is 8 m
    for i, leg in ((1, 0), (2, 1)):
        turn = float(dt[a1 & (legs == leg) & (dt == TURN_S)].sum())
        assert turn > 0
        assert ev["duration_s"][i] == pytest.approx(7.5 + share * turn)
    # uncharged: the turns at the start, the goal's stop and its turn-around (2 turns)
    cells = model.state_cell[states]
    start = start_turns_s(model, states, steps)
    at_o1 = float(dt[1:][(cells[1:] == cells[:-1]) & (cells[1:] == model.node_cell["O1"])].sum())
    assert at_o1 == pytest.approx(STOP_S + 2 * TURN_S)
    assert ev["duration_s"].sum() == pytest.approx(float(dt.sum()) - start - at_o1)
    # one leg through the same cells: no stop, and the turn-around is a detour of that leg
    one = path_traversals(model, CellRoutes(model), *walk(model, route))
    assert all(t.arc != 60 for t in one if t.kind == "traversal")


@pytest.mark.parametrize("blame", list(Blame))
def test_missed_turn_is_charged_by_the_blame_policy(model: Model, blame: Blame) -> None:
    states, steps = walk(model, ROUTE, detour=("A4", 3))  # overshoots into arc 5, comes back
    trs = path_traversals(model, CellRoutes(model), states, steps, blame)
    kinds = [(t.kind, t.arc) for t in trs]
    assert ("traversal", 5) not in kinds  # the dead-end visit is not a traversal of arc 5
    assert [a for k, a in kinds if k == "traversal"] == ARCS
    by_arc = {t.arc: t for t in trs if t.kind == "traversal"}
    clean = {t.arc: t for t in path_traversals(model, CellRoutes(model), *walk(model, ROUTE))}
    # every second of the run after the start's turns is charged somewhere, whatever the policy
    charged = float(steps["dt_s"].sum()) - start_turns_s(model, states, steps)
    assert sum(t.time_s for t in trs) == pytest.approx(charged)
    # the detour: 3 m out, a turn-around (2 turns), 3 m back
    detour_s = 6 * 100.0 / SPEED + 2 * TURN_S
    extra = {a: by_arc[a].time_s - clean[a].time_s for a in ARCS}
    others = [a for a in ARCS if a not in (4, 50)]
    assert all(abs(extra[a]) < 1e-9 for a in others)
    if blame is Blame.PAST:
        assert extra[4] >= detour_s - TURN_S and by_arc[4].blame == "past"
        assert extra[50] < TURN_S
    elif blame in (Blame.NEXT, Blame.CONNECTION):
        assert extra[50] >= detour_s - TURN_S and by_arc[50].blame == blame.value
        assert extra[4] < TURN_S
        assert by_arc[50].prior_arc == (5 if blame is Blame.NEXT else 4)
    else:
        rec = [t for t in trs if t.kind == "recovery"]
        assert len(rec) == 1 and rec[0].arc == 4
        assert rec[0].time_s >= detour_s
        assert abs(extra[50]) < 2 * TURN_S and abs(extra[4]) < 2 * TURN_S  # turn shares move


def test_paths_that_agree_merge_into_one_event_with_support(model: Model) -> None:
    states, steps = walk(model, ROUTE)
    routes = CellRoutes(model)
    a = path_traversals(model, routes, states, steps)
    shifted = [
        Traversal(t.kind, t.arc, t.entry_step + 1, t.exit_step + 1, t.time_s, t.prior_arc, t.blame)
        for t in a
    ]
    end = len(states) - 1
    merged = merge_paths(
        [PathFound(0, end, 0.9, a), PathFound(1, end, 0.7, a), PathFound(2, end + 1, 0.8, shifted)]
    )
    assert [e.traversal.arc for e in merged] == ARCS
    assert all(e.support == 3 and e.share == 1.0 for e in merged[1:])
    # the most confident path's version is kept
    assert all(e.traversal.entry_step == o.entry_step for e, o in zip(merged, a, strict=True))
    # a traversal only one of three paths could reach, found by it, has full share
    late = Traversal("traversal", 99, end + 5, end + 6, 1.0, -1, "none")
    short = [
        PathFound(0, 10, 0.9, []),
        PathFound(1, 20, 0.9, []),
        PathFound(2, end + 6, 0.5, [late]),
    ]
    assert [(e.support, e.share) for e in merge_paths(short)] == [(1, 1.0)]


def test_naive_jumps_are_expanded_along_the_cell_graph(model: Model) -> None:
    states, steps = walk(model, ROUTE)
    jumpy = states.copy()
    jumpy[5:9] = jumpy[4]  # the argmax lags, then jumps four cells at once
    trs = path_traversals(model, CellRoutes(model), jumpy, steps)
    assert [t.arc for t in trs] == ARCS


def test_events_of_real_traces(small_dataset: DataPaths) -> None:
    for part in sorted(small_dataset.events.glob("trace=*")):
        trace = part.name.removeprefix("trace=")
        ev = tables.read_partition("events", small_dataset.events, trace)
        steps = tables.read_partition("steps", small_dataset.steps, trace)
        assert ev.height > 5
        assert (ev["weight"] > 0).all() and (ev["support"] >= 1).all()
        assert ev["support_share"].is_between(0.0, 1.0, closed="right").all()
        assert (ev["exit_step"] >= ev["entry_step"]).all()
        assert (ev["exit_step"] < steps.height).all()
        assert set(ev["kind"].unique().to_list()) <= {"traversal", "recovery"}
        assert ev["day_of_week"].is_between(0, 6).all()
        assert ev["ct_s"].is_between(0, 86399).all()


def test_resumed_scans_equal_full_scans(small_dataset: DataPaths) -> None:
    from pipeline.formats.catalog import trace_model
    from pipeline.stages.traversals import paths_traversals
    from pipeline.stages.viterbi import runs_to_all_states

    checked = 0
    for part in sorted(small_dataset.viterbi.glob("trace=*"))[:3]:
        trace = part.name.removeprefix("trace=")
        model = trace_model(small_dataset, trace)
        routes = CellRoutes(model)
        steps = tables.read_partition("steps", small_dataset.steps, trace)
        runs = tables.read_partition("viterbi", small_dataset.viterbi, trace)
        paths = runs_to_all_states(runs)
        joins = runs.group_by("path", maintain_order=True).agg(pl.col("join_step").first())
        fast = paths_traversals(model, routes, paths, joins["join_step"].to_list(), steps)
        slow = [path_traversals(model, routes, p, steps) for p in paths]
        assert len(fast) == len(slow)
        for f, s in zip(fast, slow, strict=True):
            assert [(t.kind, t.arc, t.entry_step, t.exit_step, t.prior_arc) for t in f] == [
                (t.kind, t.arc, t.entry_step, t.exit_step, t.prior_arc) for t in s
            ]
            assert [t.time_s for t in f] == pytest.approx([t.time_s for t in s])
        checked += sum(j >= 0 for j in joins["join_step"].to_list())
    assert checked > 20  # most paths did resume
