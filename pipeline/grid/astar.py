"""The A* kernel of the grid planners: 4-connected, Manhattan heuristic, per-cell entry costs, in
numba; and the memory updates of the reference planners A* and SA*.

Costs are fixed-point integers: ``SCALE`` units are one step; ``cost[r, c]`` is what entering cell
(r, c) costs (at least ``SCALE``), a negative cost (``WALL``) marks a wall. The heuristic is the
Manhattan distance times ``SCALE``, admissible and consistent because no cell costs less than one
step. A* and SA* search unit costs (``unit_costs`` of their memory map); the observant planners
(``pipeline.grid.costed``) search costs built from what they observed. One kernel for all: the
unit-cost twin it replaced was no faster by enough to keep (bench/bench_grid.py).

Nodes are flat cell indices ``r * W + c``. All work arrays are allocated once per map
(``SearchBuffers``) and reused: a generation stamp marks which entries belong to the current
search, so nothing is cleared between searches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from pipeline.grid.env import DOWN, LEFT, RIGHT, UP, WAIT

EXPANSION_CAP = 10_000
SCALE = 16  # cost units per step
WALL = -1


@dataclass
class SearchBuffers:
    """Reusable arrays of one map: per-cell g, parent and stamps (N,), a binary heap."""

    g: NDArray[np.int32]
    parent: NDArray[np.int32]
    seen: NDArray[np.int32]
    closed: NDArray[np.int32]
    heap_key: NDArray[np.int64]
    heap_node: NDArray[np.int32]
    stamp: NDArray[np.int32]  # (1,), the current generation


def search_buffers(height: int, width: int, cap: int = EXPANSION_CAP) -> SearchBuffers:
    """Buffers for searches on an H x W map with at most ``cap`` expansions."""
    n = height * width
    heap = 4 * min(cap, n) + 8  # each expansion pushes at most 4 entries (lazy deletion)
    return SearchBuffers(
        g=np.zeros(n, np.int32),
        parent=np.zeros(n, np.int32),
        seen=np.zeros(n, np.int32),
        closed=np.zeros(n, np.int32),
        heap_key=np.zeros(heap, np.int64),
        heap_node=np.zeros(heap, np.int32),
        stamp=np.zeros(1, np.int32),
    )


@numba.njit(cache=True, inline="always")
def _push(key: NDArray[np.int64], node: NDArray[np.int32], size: int, k: int, v: int) -> int:
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if key[p] <= k:
            break
        key[i] = key[p]
        node[i] = node[p]
        i = p
    key[i] = k
    node[i] = v
    return size + 1


@numba.njit(cache=True, inline="always")
def _pop(key: NDArray[np.int64], node: NDArray[np.int32], size: int) -> tuple[int, int]:
    """Remove the root; returns (its node, new size)."""
    top = node[0]
    size -= 1
    k = key[size]
    v = node[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and key[c + 1] < key[c]:
            c += 1
        if key[c] >= k:
            break
        key[i] = key[c]
        node[i] = node[c]
        i = c
    key[i] = k
    node[i] = v
    return top, size


@numba.njit(cache=True)
def astar(
    cost: NDArray[np.int32],
    start: int,
    goal: int,
    cap: int,
    g: NDArray[np.int32],
    parent: NDArray[np.int32],
    seen: NDArray[np.int32],
    closed: NDArray[np.int32],
    heap_key: NDArray[np.int64],
    heap_node: NDArray[np.int32],
    stamp: NDArray[np.int32],
    path: NDArray[np.int32],
) -> tuple[int, int, bool, int, int]:
    """A* from ``start`` to ``goal`` over entry costs ``cost`` (H, W) int32 (< 0 = wall); the one
    search kernel of every grid planner (unit costs, ``unit_costs``, for A* and SA*).

    Returns (action, expansions, found, path length, path cost). ``path[:length]`` receives the
    flat cells from the first step to the target: the goal when found, else (cap reached or open
    list empty) the expanded cell of least Manhattan distance to the goal (first expanded among
    ties), as in the reference planners; WAIT and length 0 when that is the start. Ties in f go to
    smaller h. The start cell's own cost is never paid.
    """
    h_, w = cost.shape
    if start == goal:
        return WAIT, 0, True, 0, 0
    stamp[0] += 1
    gen = stamp[0]
    gr = goal // w
    gc = goal % w
    sr = start // w
    sc = start % w
    h0 = abs(sr - gr) + abs(sc - gc)
    g[start] = 0
    parent[start] = start
    seen[start] = gen
    size = _push(heap_key, heap_node, 0, (np.int64(h0 * SCALE) << 16) | h0, start)
    expansions = 0
    best = start
    best_h = h0
    found = False
    while size > 0 and expansions < cap:
        u, size = _pop(heap_key, heap_node, size)
        if closed[u] == gen:
            continue
        closed[u] = gen
        expansions += 1
        if u == goal:
            found = True
            break
        ur = u // w
        uc = u % w
        hu = abs(ur - gr) + abs(uc - gc)
        if hu < best_h:
            best_h = hu
            best = u
        for d in range(4):
            if d == 0:
                vr, vc = ur - 1, uc
            elif d == 1:
                vr, vc = ur + 1, uc
            elif d == 2:
                vr, vc = ur, uc - 1
            else:
                vr, vc = ur, uc + 1
            if vr < 0 or vr >= h_ or vc < 0 or vc >= w:
                continue
            cv = cost[vr, vc]
            if cv < 0:
                continue
            v = vr * w + vc
            if closed[v] == gen:
                continue
            gv = g[u] + cv
            if seen[v] == gen and g[v] <= gv:
                continue
            seen[v] = gen
            g[v] = gv
            parent[v] = u
            hv = abs(vr - gr) + abs(vc - gc)
            size = _push(heap_key, heap_node, size, (np.int64(gv + hv * SCALE) << 16) | hv, v)
    target = goal if found else best
    if target == start:
        return WAIT, expansions, found, 0, 0
    length = 0
    n = target
    while n != start:
        length += 1
        n = parent[n]
    n = target
    for i in range(length - 1, -1, -1):
        path[i] = n
        n = parent[n]
    return step_action(start, path[0], w), expansions, found, length, g[target]


@numba.njit(cache=True)
def step_action(src: int, dst: int, width: int) -> int:
    """The action moving from flat cell ``src`` to the 4-neighbour ``dst`` (WAIT if equal)."""
    dr = dst // width - src // width
    if dr == -1:
        return UP
    if dr == 1:
        return DOWN
    dc = dst % width - src % width
    if dc == -1:
        return LEFT
    if dc == 1:
        return RIGHT
    return WAIT


@numba.njit(cache=True)
def unit_costs(memory: NDArray[np.uint8], out: NDArray[np.int32], r0: int = 0, r1: int = -1,
               c0: int = 0, c1: int = -1) -> None:  # fmt: skip
    """The reference planners' costs: ``WALL`` where ``memory`` is nonzero, one step elsewhere;
    only rows [r0, r1) x columns [c0, c1) (clipped to the map; -1: to the end), the cells whose
    memory may have changed since ``out`` was last brought up to date."""
    h, w = memory.shape
    r1 = h if r1 < 0 else min(r1, h)
    c1 = w if c1 < 0 else min(c1, w)
    for i in range(max(r0, 0), r1):
        for j in range(max(c0, 0), c1):
            out[i, j] = WALL if memory[i, j] else SCALE


@numba.njit(cache=True)
def window_span(r: int, c: int, d: int, h: int, w: int) -> tuple[int, int, int, int]:
    """The rows i0..i1 and columns j0..j1 (ends exclusive) of a d x d window centred on (r, c)
    that lie on an h x w map; window cell (i, j) is map cell (r - d // 2 + i, c - d // 2 + j)."""
    rad = d // 2
    return max(rad - r, 0), min(h - r + rad, d), max(rad - c, 0), min(w - c + rad, d)


@numba.njit(cache=True)
def remember_blocked(memory: NDArray[np.uint8], window: NDArray[np.bool_], r: int, c: int) -> None:
    """A*'s memory: every cell of the window (centred on (r, c)) seen blocked stays blocked."""
    h, w = memory.shape
    rad = window.shape[0] // 2
    i0, i1, j0, j1 = window_span(r, c, window.shape[0], h, w)
    for i in range(i0, i1):
        for j in range(j0, j1):
            if window[i, j]:
                memory[r - rad + i, c - rad + j] = 1


@numba.njit(cache=True)
def _see_window(
    memory: NDArray[np.uint8],
    seen_free: NDArray[np.uint8],
    tagged: NDArray[np.uint8],
    window: NDArray[np.bool_],
    r: int,
    c: int,
) -> None:
    """Cells in view (window centred at (r, c)) take their current status; a cell seen free
    before and blocked now is tagged stochastic. Both SA* rules start so."""
    h, w = memory.shape
    rad = window.shape[0] // 2
    i0, i1, j0, j1 = window_span(r, c, window.shape[0], h, w)
    for i in range(i0, i1):
        mr = r - rad + i
        for j in range(j0, j1):
            mc = c - rad + j
            if window[i, j]:
                if seen_free[mr, mc]:
                    tagged[mr, mc] = 1
                memory[mr, mc] = 1
            else:
                seen_free[mr, mc] = 1
                memory[mr, mc] = 0


@numba.njit(cache=True)
def remember_stochastic(
    memory: NDArray[np.uint8],
    seen_free: NDArray[np.uint8],
    tagged: NDArray[np.uint8],
    window: NDArray[np.bool_],
    r: int,
    c: int,
    pr: int,
    pc: int,
) -> None:
    """SA*'s memory update for the window at (r, c), the previous window having been at (pr, pc).

    Cells in view take their current status; a cell seen free before and blocked now is tagged
    stochastic; tagged cells of the previous window that are out of view now are freed, on every
    side of the window (pr < 0: no previous window).
    """
    h, w = memory.shape
    rad = window.shape[0] // 2
    _see_window(memory, seen_free, tagged, window, r, c)
    if pr < 0:
        return
    for mr in range(max(pr - rad, 0), min(pr + rad + 1, h)):
        for mc in range(max(pc - rad, 0), min(pc + rad + 1, w)):
            out_of_view = abs(mr - r) > rad or abs(mc - c) > rad
            if out_of_view and tagged[mr, mc]:
                memory[mr, mc] = 0


@numba.njit(cache=True)
def remember_stochastic_study(
    memory: NDArray[np.uint8],
    seen_free: NDArray[np.uint8],
    tagged: NDArray[np.uint8],
    window: NDArray[np.bool_],
    r: int,
    c: int,
    pr: int,
    pc: int,
) -> None:
    """SA*'s memory update as the study's published code does it (its one-edge forgetting).

    Cells in view and tagging as ``remember_stochastic``. Tagged cells are then freed along one
    line just outside the window only, chosen by comparing the window's top-left corner
    (r - R, c - R) with the previous position (pr, pc) (the current one at the first step):
    corner row > pr: the row above the window; corner row < pr: the row below it; else corner
    column > pc: the column left of it; else the column right of it. For R >= 2 that is always
    the row just below the window (r + R + 1): tagged cells that leave the window upwards or
    sideways stay blocked in memory until seen free again.
    """
    h, w = memory.shape
    d = window.shape[0]
    rad = d // 2
    _see_window(memory, seen_free, tagged, window, r, c)
    if pr < 0:
        pr, pc = r, c
    nr, nc = r - rad, c - rad
    if nr > pr or nr < pr:
        mr = nr - 1 if nr > pr else nr + d
        if 0 <= mr < h:
            for mc in range(max(nc, 0), min(nc + d, w)):
                if tagged[mr, mc]:
                    memory[mr, mc] = 0
    else:
        mc = nc - 1 if nc > pc else nc + d
        if 0 <= mc < w:
            for mr in range(max(nr, 0), min(nr + d, h)):
                if tagged[mr, mc]:
                    memory[mr, mc] = 0
