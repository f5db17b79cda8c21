"""A bag's own state model: positions along each directed arc of a world, and its nodes.

Every arc is a straight segment between its two nodes and is driven either way: directed arc
``2 * i`` runs u -> v of the i-th arc (sorted by id), ``2 * i + 1`` runs v -> u. A directed arc
of length L is cut into ``m = ceil(L / spacing)`` equal pieces; its interior positions
``j = 1 .. m - 1`` (``j * L / m`` metres from its start) are states of their own, and both its
ends are the node states, shared by every directed arc that meets there. A state has a map
position (m), and a heading (rad: the directed arc's; NaN for a node, where the robot turns).
States are also binned on a square grid (``GRID_M``) so that a particle cloud finds the states
near it without looking at all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.model.world import World

SPACING_M = 0.25  # target distance between two positions along an arc
GRID_M = 0.5  # side of the grid cells that index the states by position


@dataclass(frozen=True, eq=False)
class ArcModel:
    """Directed arcs (D,), their positions as states (S,), the node states, a grid index."""

    arc_ids: np.ndarray  # (D,) int32 world arc id of each directed arc
    start: np.ndarray  # (D,) int32 node index it leaves
    end: np.ndarray  # (D,) int32 node index it reaches
    length: np.ndarray  # (D,) float64 m
    pieces: np.ndarray  # (D,) int32 m: positions j = 0..m, 0 and m being the nodes
    base: np.ndarray  # (D,) int32 state of position j = 1 (interior states base .. base+m-2)
    heading: np.ndarray  # (D,) float64 rad
    out_ptr: np.ndarray  # (N+1,) int32 CSR of the directed arcs leaving each node
    out_arc: np.ndarray  # (sum,) int32
    node_ids: tuple[str, ...]  # (N,) world node ids, sorted; node n is state n
    state_x: np.ndarray  # (S,) float64 m
    state_y: np.ndarray  # (S,) float64 m
    state_h: np.ndarray  # (S,) float64 rad, NaN at nodes
    state_arc: np.ndarray  # (S,) int32 directed arc, -1 at nodes
    state_pos: np.ndarray  # (S,) int32 position j on it (0 at nodes)
    grid_origin: tuple[float, float]  # m, the grid's lower-left corner
    grid_shape: tuple[int, int]  # (nx, ny)
    grid_ptr: np.ndarray  # (nx * ny + 1,) int32 CSR: the states in each grid cell
    grid_state: np.ndarray  # (S,) int32

    @property
    def n_states(self) -> int:
        return int(self.state_x.size)

    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    def offset(self, state: int) -> float:
        """Metres from the start of the state's directed arc (0 at a node)."""
        d = int(self.state_arc[state])
        if d < 0:
            return 0.0
        return float(self.state_pos[state] * self.length[d] / self.pieces[d])


def arc_model(world: World, spacing: float = SPACING_M) -> ArcModel:
    """The arc-position state model of a world (positions ``spacing`` m apart at most)."""
    node_ids = tuple(sorted(world.nodes))
    index = {n: i for i, n in enumerate(node_ids)}
    nx_ = np.array([world.nodes[n].x for n in node_ids], dtype=np.float64)
    ny_ = np.array([world.nodes[n].y for n in node_ids], dtype=np.float64)
    arcs = [world.arcs[i] for i in sorted(world.arcs)]
    ids, start, end = [], [], []
    for a in arcs:
        u, v = index[a.u], index[a.v]
        ids += [a.id, a.id]
        start += [u, v]
        end += [v, u]
    s = np.array(start, dtype=np.int32)
    e = np.array(end, dtype=np.int32)
    dx, dy = nx_[e] - nx_[s], ny_[e] - ny_[s]
    length = np.maximum(np.hypot(dx, dy), 1e-3)
    pieces = np.array([max(1, math.ceil(L / spacing - 1e-9)) for L in length], dtype=np.int32)
    n = len(node_ids)
    base = (n + np.r_[0, np.cumsum(pieces - 1)[:-1]]).astype(np.int32)
    total = n + int((pieces - 1).sum())
    sx, sy = np.empty(total), np.empty(total)
    sh = np.full(total, np.nan)
    sarc = np.full(total, -1, dtype=np.int32)
    spos = np.zeros(total, dtype=np.int32)
    sx[:n], sy[:n] = nx_, ny_
    heading = np.arctan2(dy, dx)
    for d in range(s.size):
        j = np.arange(1, pieces[d])
        f = j / pieces[d]
        at = slice(int(base[d]), int(base[d]) + j.size)
        sx[at] = nx_[s[d]] + f * dx[d]
        sy[at] = ny_[s[d]] + f * dy[d]
        sh[at], sarc[at], spos[at] = heading[d], d, j
    order = np.argsort(s, kind="stable").astype(np.int32)
    out_ptr = np.r_[0, np.cumsum(np.bincount(s, minlength=n))].astype(np.int32)
    x0, y0 = float(sx.min()) - GRID_M, float(sy.min()) - GRID_M
    gx = int((sx.max() - x0) // GRID_M) + 2
    gy = int((sy.max() - y0) // GRID_M) + 2
    cell = ((sx - x0) // GRID_M).astype(np.int64) * gy + ((sy - y0) // GRID_M).astype(np.int64)
    by_cell = np.argsort(cell, kind="stable").astype(np.int32)
    grid_ptr = np.r_[0, np.cumsum(np.bincount(cell, minlength=gx * gy))].astype(np.int32)
    return ArcModel(
        arc_ids=np.array(ids, dtype=np.int32),
        start=s,
        end=e,
        length=length,
        pieces=pieces,
        base=base,
        heading=heading,
        out_ptr=out_ptr,
        out_arc=order,
        node_ids=node_ids,
        state_x=sx,
        state_y=sy,
        state_h=sh,
        state_arc=sarc,
        state_pos=spos,
        grid_origin=(x0, y0),
        grid_shape=(gx, gy),
        grid_ptr=grid_ptr,
        grid_state=by_cell,
    )
