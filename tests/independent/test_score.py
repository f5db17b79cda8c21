"""The scorer on a hand-made truth and recovery whose figures are known by hand."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.independent.score import Event, Truth, score, world_edge_arcs

S = 1_000_000_000
# nav2 edge -> arcs: edge 5 is a skip edge the importer split into arcs 3 and 4
EDGE_ARCS = {1: [1], 2: [2], 5: [3, 4], 6: [6], 7: [7]}


def _t(edge: int, a: float, b: float, length: float = 5.0) -> Truth:
    return Truth("run-0", edge, int(a * S), int(b * S), 1.0, length)


def _e(arc: int, a: float, b: float, w: float, length: float = 5.0) -> Event:
    return Event("run-0", arc, int(a * S), int(b * S), w, length)


TRUTH = [_t(1, 0, 10), _t(2, 10, 20), _t(5, 20, 40, 10.0), _t(6, 40, 50)]
EVENTS = [
    _e(1, 0, 10, 1.1),  # exact
    _e(2, 12, 20, 0.8),  # IoU 0.8, enters 2 s late
    _e(7, 14, 16, 0.3),  # spurious, inside the last one, too fast
    _e(3, 20, 30, 1.0),  # with the next: the skip edge's chain, merged weight 1.2
    _e(4, 30, 40, 1.4),
    _e(6, 46, 60, 1.0),  # IoU 0.2: no match
]


def test_known_figures() -> None:
    fig = score(TRUTH, EVENTS, EDGE_ARCS)
    assert fig["matched"] == 3 and fig["recovered_events"] == 6
    assert fig["precision"] == pytest.approx(4 / 6)  # the chain's two events are matched
    assert fig["recall"] == pytest.approx(3 / 4)
    assert fig["f1"] == pytest.approx(12 / 17)
    assert fig["weight_error_median"] == pytest.approx(0.2)
    assert fig["weight_error_p90"] == pytest.approx(0.2)
    assert fig["overlap_s"] == pytest.approx(2.0) and fig["overlapping_events"] == 2
    assert fig["traces_with_overlap"] == 1
    assert fig["too_fast_events"] == 1
    assert fig["entry_error_s_median"] == pytest.approx(0.0)
    assert fig["entry_abs_error_s_p90"] == pytest.approx(1.6)
    assert fig["exit_error_s_median"] == pytest.approx(0.0)
    assert fig["duration_ratio_median"] == pytest.approx(1.0)
    assert fig["unmatched_events"] == 2


def test_a_chain_matches_only_a_split_edge_and_only_once() -> None:
    # edge 2 maps onto one arc: two events on it are never merged into one match
    fig = score([_t(2, 0, 10)], [_e(2, 0, 4, 1.0), _e(2, 4, 10, 1.0)], EDGE_ARCS)
    assert fig["matched"] == 1 and fig["recall"] == 1.0 and fig["precision"] == 0.5
    # a wrong trace never matches; events of traces without truth are not counted
    fig = score([_t(1, 0, 10)], [Event("run-1", 1, 0, 10 * S, 1.0)], EDGE_ARCS)
    assert fig["matched"] == 0 and fig["recovered_events"] == 0


def test_an_event_inside_the_true_traversal_matches_but_not_by_iou() -> None:
    # recovered 4 s of a 10 s traversal: overlap / shorter = 1, IoU = 0.4
    fig = score([_t(1, 0, 10)], [_e(1, 3, 7, 0.4)], EDGE_ARCS)
    assert fig["f1"] == 1.0 and fig["f1_iou"] == 0.0
    assert fig["duration_ratio_median"] == pytest.approx(0.4)
    assert fig["entry_error_s_median"] == pytest.approx(3.0)
    assert fig["exit_error_s_median"] == pytest.approx(-3.0)


def test_a_split_skip_edge_maps_onto_its_chain_of_arcs(tmp_path: Path) -> None:
    # a world as the importer writes one where edge 5018 (203 -> 205) passes over node 204
    world = tmp_path / "w.yaml"
    world.write_text(
        "nodes:\n"
        "  - {id: '203', x: 0.0, y: 0.0}\n  - {id: '204', x: 3.0, y: 0.0}\n"
        "  - {id: '205', x: 7.0, y: 0.0}\n"
        "arcs:\n"
        "  - {id: 5008, from: '203', to: '204', forward: [5008, 5018], reverse: [5009, 5019]}\n"
        "  - {id: 5010, from: '204', to: '205', forward: [5010, 5018], reverse: [5011, 5019]}\n"
    )
    edge_arcs, length = world_edge_arcs(world)
    assert edge_arcs[5018] == [5008, 5010] and edge_arcs[5019] == [5008, 5010]
    assert edge_arcs[5008] == [5008] and length == {5008: 3.0, 5010: 4.0}
    truth = [Truth("run-0", 5018, 0, 14 * S, 1.0, 7.0)]
    events = [_e(5008, 0, 6, 1.0, 3.0), _e(5010, 6, 14, 1.0, 4.0)]
    fig = score(truth, events, edge_arcs)
    assert fig["matched"] == 1 and fig["precision"] == 1.0 and fig["recall"] == 1.0
