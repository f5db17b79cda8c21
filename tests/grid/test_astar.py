"""The grid's shared kernels: the window's span on the map, A*'s and SA*'s memory updates."""

from __future__ import annotations

import numpy as np

from pipeline.grid.astar import remember_blocked, remember_stochastic, window_span


def test_window_span_is_the_part_of_the_window_on_the_map() -> None:
    for d in (1, 3, 5):
        rad = d // 2
        for h, w in ((1, 1), (4, 6), (7, 3)):
            for r in range(-1, h + 1):
                for c in range(-1, w + 1):
                    i0, i1, j0, j1 = window_span(r, c, d, h, w)
                    on_map = {
                        (i, j)
                        for i in range(d)
                        for j in range(d)
                        if 0 <= r - rad + i < h and 0 <= c - rad + j < w
                    }
                    got = {(i, j) for i in range(i0, i1) for j in range(j0, j1)}
                    assert got == on_map, (d, h, w, r, c)


def test_memory_updates_clip_the_window_at_the_map_edge() -> None:
    window = np.ones((3, 3), np.bool_)
    memory = np.zeros((4, 5), np.uint8)
    remember_blocked(memory, window, 0, 0)  # a corner: four of the nine cells are on the map
    assert memory.sum() == 4 and memory[:2, :2].all()
    memory = np.zeros((4, 5), np.uint8)
    seen_free, tagged = np.zeros_like(memory), np.zeros_like(memory)
    window[1, 1] = False
    remember_stochastic(memory, seen_free, tagged, window, 3, 4, -1, -1)
    assert memory.sum() == 3 and seen_free[3, 4] == 1 and tagged.sum() == 0
    window[:] = True  # the free cell turns blocked: a stochastic obstacle
    remember_stochastic(memory, seen_free, tagged, window, 3, 4, 3, 4)
    assert tagged[3, 4] == 1 and memory[3, 4] == 1
