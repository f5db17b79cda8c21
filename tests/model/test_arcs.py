"""The arc-position state model of a world."""

from __future__ import annotations

import numpy as np

from pipeline.model.arcs import GRID_M, SPACING_M, arc_model
from pipeline.model.world import load_world


def test_positions_lie_along_both_directions_of_every_arc() -> None:
    world = load_world("depot")
    am = arc_model(world)
    assert am.arc_ids.size == 2 * len(world.arcs)
    assert am.n_nodes == len(world.nodes)
    for d in range(am.arc_ids.size):
        a = world.arcs[int(am.arc_ids[d])]
        assert abs(am.length[d] - a.length) < 1e-6
        ends = {am.node_ids[am.start[d]], am.node_ids[am.end[d]]}
        assert ends == {a.u, a.v}
        states = np.flatnonzero(am.state_arc == d)
        assert states.size == am.pieces[d] - 1
        assert am.length[d] / am.pieces[d] <= SPACING_M + 1e-9
        # on the segment, in order, facing the arc's end
        sx, sy = am.state_x[am.start[d]], am.state_y[am.start[d]]
        off = np.hypot(am.state_x[states] - sx, am.state_y[states] - sy)
        assert np.all(np.diff(off) > 0) and off.max() < am.length[d]
        assert np.allclose(am.state_h[states], am.heading[d])
    assert np.isnan(am.state_h[: am.n_nodes]).all()


def test_every_node_lists_the_arcs_leaving_it_and_the_grid_every_state() -> None:
    am = arc_model(load_world("depot"))
    for n in range(am.n_nodes):
        out = am.out_arc[am.out_ptr[n] : am.out_ptr[n + 1]]
        assert (am.start[out] == n).all()
    assert sorted(am.grid_state.tolist()) == list(range(am.n_states))
    gy = am.grid_shape[1]
    for c in range(am.grid_ptr.size - 1):
        for s in am.grid_state[am.grid_ptr[c] : am.grid_ptr[c + 1]]:
            ix = int((am.state_x[s] - am.grid_origin[0]) // GRID_M)
            iy = int((am.state_y[s] - am.grid_origin[1]) // GRID_M)
            assert ix * gy + iy == c
