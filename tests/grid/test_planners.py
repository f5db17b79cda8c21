"""The planners: optimality on static maps (against networkx), the greedy action, SA*'s memory."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from pipeline.grid.astar import (
    astar,
    remember_blocked,
    remember_stochastic,
    remember_stochastic_study,
    search_buffers,
    unit_costs,
)
from pipeline.grid.env import DOWN, LEFT, RIGHT, UP, WAIT, GridEnv, Instance, Observation
from pipeline.grid.maps import SCALED_MAPS, grid_map, load_scaled_maps, procedural_map
from pipeline.grid.planners import PLANNERS, GridPlanner, register_planner
from pipeline.grid.protocol import run_episode
from pipeline.grid.registry import make_planner, planner_names


def grid_graph(blocked: np.ndarray) -> nx.Graph:
    g = nx.grid_2d_graph(*blocked.shape)
    g.remove_nodes_from([tuple(map(int, c)) for c in np.argwhere(blocked)])
    return g


def search(
    blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int], cap: int = 10_000
) -> tuple[int, int, int]:
    """(action, expansions, path length or -1) of the kernel on unit costs."""
    h, w = blocked.shape
    b = search_buffers(h, w, cap)
    cost = np.zeros((h, w), np.int32)
    unit_costs(blocked.astype(np.uint8), cost)
    a, e, found, n, _ = astar(
        cost, start[0] * w + start[1], goal[0] * w + goal[1], cap,
        b.g, b.parent, b.seen, b.closed, b.heap_key, b.heap_node, b.stamp,
        np.zeros(h * w, np.int32),
    )  # fmt: skip
    return int(a), int(e), int(n) if found else -1


def test_astar_path_lengths_match_networkx_on_a_random_map() -> None:
    m = procedural_map(40, 40, 0.3, seed=11)
    g = grid_graph(m.blocked)
    rng = np.random.default_rng(0)
    free = [tuple(map(int, c)) for c in np.argwhere(~m.blocked)]
    for _ in range(60):
        s, t = (free[i] for i in rng.choice(len(free), 2, replace=False))
        _, _, length = search(m.blocked, s, t, cap=1600)
        expected = nx.shortest_path_length(g, s, t) if nx.has_path(g, s, t) else -1
        assert length == expected


@pytest.mark.parametrize("name", ["astar", "sastar"])
def test_planners_walk_optimal_paths_on_fully_visible_static_maps(name: str) -> None:
    maps = [procedural_map(24, 24, 0.25, seed=s) for s in range(3)]
    if SCALED_MAPS.exists():
        maps.append(load_scaled_maps()["wc3-stromguarde"])
    for m in maps:
        g = grid_graph(m.blocked)
        for seed in range(4):
            radius = max(m.shape)  # the window covers the whole map from anywhere
            env = GridEnv(Instance(m, seed, 0), radius=radius)
            row = run_episode(Instance(m, seed, 0), name, radius=radius)
            assert row["success"]
            assert row["steps"] == nx.shortest_path_length(g, env.start, env.goal)
            assert row["steps"] == row["shortest"]


def test_greedy_action_heads_for_the_expanded_cell_nearest_a_cut_off_goal() -> None:
    blocked = np.zeros((5, 9), dtype=bool)
    blocked[:, 6] = True  # a wall cuts the goal off
    goal = (2, 8)
    assert search(blocked, (2, 0), goal)[0] == RIGHT  # towards (2, 5), h = 3
    assert search(blocked, (0, 5), goal)[0] == DOWN
    assert search(blocked, (4, 5), goal)[0] == UP
    action, expansions, length = search(blocked, (2, 5), goal)
    assert (action, length) == (WAIT, -1)  # the start is the nearest cell: wait
    assert expansions == int((~blocked[:, :6]).sum())  # the open list emptied
    blocked2 = np.zeros((5, 9), dtype=bool)
    blocked2[1:, 3] = True
    blocked2[0, 4] = True
    # the start's side is closed except via (0, 3); nearest expanded cell is (2, 2) -> wait at it
    assert search(blocked2, (2, 2), goal)[0] == WAIT
    assert search(blocked2, (2, 0), goal)[0] == RIGHT
    assert search(blocked2, (2, 5), goal)[0] == RIGHT


def test_expansion_cap_triggers_the_greedy_action() -> None:
    blocked = np.zeros((30, 30), dtype=bool)
    action, expansions, length = search(blocked, (0, 0), (29, 29), cap=5)
    assert expansions == 5 and length == -1 and action in (DOWN, RIGHT)
    assert search(blocked, (0, 0), (29, 29), cap=1)[0] == WAIT  # only the start expanded


def window_at(truth: np.ndarray, r: int, c: int, radius: int) -> np.ndarray:
    h, w = truth.shape
    padded = np.ones((h + 2 * radius, w + 2 * radius), dtype=bool)
    padded[radius : radius + h, radius : radius + w] = truth
    return padded[r : r + 2 * radius + 1, c : c + 2 * radius + 1].copy()


@pytest.mark.parametrize("direction", ["up", "down", "left", "right"])
def test_sastar_forgets_tagged_cells_leaving_the_window_on_every_side(direction: str) -> None:
    radius, size = 2, 15
    centre = (7, 7)
    step = {"up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)}[direction]
    # the cell on the edge opposite to the move: it leaves the window with the move
    cell = (centre[0] - 2 * step[0], centre[1] - 2 * step[1])
    static = (cell[0] + step[1], cell[1] + step[0])  # a neighbour on the same edge, always blocked
    mem = np.zeros((size, size), np.uint8)
    seen_free = np.zeros_like(mem)
    tagged = np.zeros_like(mem)
    astar_mem = np.zeros_like(mem)
    truth = np.zeros((size, size), dtype=bool)
    truth[static] = True
    r, c = centre
    remember_stochastic(mem, seen_free, tagged, window_at(truth, r, c, radius), r, c, -1, -1)
    truth[cell] = True  # an obstacle appears on the cell seen free
    remember_stochastic(mem, seen_free, tagged, window_at(truth, r, c, radius), r, c, r, c)
    remember_blocked(astar_mem, window_at(truth, r, c, radius), r, c)
    assert mem[cell] == 1 and tagged[cell] == 1 and tagged[static] == 0
    nr, nc = r + step[0], c + step[1]
    remember_stochastic(mem, seen_free, tagged, window_at(truth, nr, nc, radius), nr, nc, r, c)
    remember_blocked(astar_mem, window_at(truth, nr, nc, radius), nr, nc)
    assert mem[cell] == 0  # tagged and out of view: free again
    assert mem[static] == 1  # never seen free: stays blocked
    assert astar_mem[cell] == 1  # A* never forgets


@pytest.mark.parametrize("direction", ["up", "down", "left", "right"])
def test_study_sastar_forgets_only_the_row_just_below_the_window(direction: str) -> None:
    radius, size = 2, 15
    centre = (7, 7)
    step = {"up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)}[direction]
    cell = (centre[0] - 2 * step[0], centre[1] - 2 * step[1])  # leaves the window with the move
    mem, seen_free, tagged = (np.zeros((size, size), np.uint8) for _ in range(3))
    truth = np.zeros((size, size), dtype=bool)
    r, c = centre
    remember_stochastic_study(mem, seen_free, tagged, window_at(truth, r, c, radius), r, c, -1, -1)
    truth[cell] = True
    remember_stochastic_study(mem, seen_free, tagged, window_at(truth, r, c, radius), r, c, r, c)
    assert mem[cell] == 1 and tagged[cell] == 1
    nr, nc = r + step[0], c + step[1]
    win = window_at(truth, nr, nc, radius)
    remember_stochastic_study(mem, seen_free, tagged, win, nr, nc, r, c)
    # only a cell that is now in the row just below the window (the agent moved up) is freed
    assert mem[cell] == (0 if direction == "up" else 1)
    every = (mem.copy(), seen_free.copy(), tagged.copy())
    remember_stochastic(every[0], every[1], every[2], win, nr, nc, r, c)
    assert every[0][cell] == 0  # sastar frees it on every side


def test_study_sastar_is_registered_and_differs_from_sastar_on_real_episodes() -> None:
    assert {"sastar", "sastar-study"} <= set(planner_names())
    m = procedural_map(40, 40, 0.1, seed=7)
    rows = {p: [run_episode(Instance(m, s, 60), p) for s in range(6)]
            for p in ("sastar", "sastar-study")}  # fmt: skip
    assert [r["steps"] for r in rows["sastar"]] != [r["steps"] for r in rows["sastar-study"]]
    zero = [run_episode(Instance(m, s, 0), p)["steps"] for s in range(3)
            for p in ("sastar", "sastar-study")]  # fmt: skip
    assert zero[0::2] == zero[1::2]  # no stochastic obstacle: nothing is tagged, same walk


def test_sastar_uses_the_current_status_of_cells_in_view() -> None:
    p = make_planner("sastar")
    p.reset((9, 9), (8, 8))
    truth = np.zeros((9, 9), dtype=bool)
    truth[4, 5] = True
    p.act(Observation(window_at(truth, 4, 4, 5), (4, 4), (8, 8), 0))
    assert p.memory[4, 5] == 1  # type: ignore[attr-defined]
    truth[4, 5] = False
    p.act(Observation(window_at(truth, 4, 4, 5), (4, 4), (8, 8), 1))
    assert p.memory[4, 5] == 0  # type: ignore[attr-defined]
    a = make_planner("astar")
    a.reset((9, 9), (8, 8))
    truth[4, 5] = True
    a.act(Observation(window_at(truth, 4, 4, 5), (4, 4), (8, 8), 0))
    truth[4, 5] = False
    a.act(Observation(window_at(truth, 4, 4, 5), (4, 4), (8, 8), 1))
    assert a.memory[4, 5] == 1  # type: ignore[attr-defined]


def test_registry_makes_planners_by_name_and_takes_new_ones() -> None:
    assert planner_names()[:2] == ["astar", "sastar"]
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        make_planner("nope")

    @register_planner("test-always-right")
    class AlwaysRight(GridPlanner):
        def reset(self, shape: tuple[int, int], goal: tuple[int, int]) -> None:
            self.seen = 0

        def act(self, obs: Observation) -> int:
            self.seen += 1
            return RIGHT if obs.t % 2 == 0 else LEFT

    try:
        row = run_episode(
            Instance(grid_map("open", np.zeros((8, 8), bool)), 0, 0),
            "test-always-right",
            horizon=10,
        )
        assert (
            row["planner"] == "test-always-right" and row["steps"] <= 10 and row["expansions"] == 0
        )
        with pytest.raises(ValueError, match="registered twice"):
            register_planner("test-always-right")(AlwaysRight)
    finally:
        del PLANNERS["test-always-right"]


@pytest.mark.parametrize("name", ["astar", "sastar", "sastar-study"])
def test_costs_kept_up_to_date_where_memory_changes_equal_the_whole_map(name: str) -> None:
    m = procedural_map(40, 40, 0.15, seed=3)
    checked = 0

    def same(env: GridEnv, obs: Observation, action: int, planner: GridPlanner) -> None:
        nonlocal checked
        full = np.zeros(env.shape, np.int32)
        unit_costs(planner.memory, full)  # type: ignore[attr-defined]
        assert np.array_equal(planner.cost, full)  # type: ignore[attr-defined]
        checked += 1

    for seed in range(3):
        run_episode(Instance(m, seed, 80), name, observer=same, horizon=150)
    assert checked > 150
