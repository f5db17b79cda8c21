"""A* with learned costs: through the lobby at 09:00, around it at lunch; optimal, admissible."""

from __future__ import annotations

import dataclasses
import heapq
import itertools
from datetime import datetime

import pytest

from pipeline.core.errors import SitcostError
from pipeline.model.costs import CostLookup
from pipeline.model.planner import MODES, NoRoute, Planner
from pipeline.model.settings import TrainingSettings
from pipeline.model.world import load_world
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le
from tests.model.test_site import one_way_site

WED = datetime(2025, 3, 12)
LOBBY_WAY = [5, 12, 13, 30]
BYPASS = [50, 51, 52, 53]


@pytest.fixture(scope="module")
def planner(tmp_path_factory: pytest.TempPathFactory) -> Planner:
    dp = le.write_dataset(tmp_path_factory.mktemp("lobby"))
    train_stage(dp, TrainingSettings(min_events=25, seed=0))
    return Planner(le.world(), CostLookup.load(dp.costs), speed_cm_s=35.0)


def contains(route: list[int], part: list[int]) -> bool:
    return any(route[i : i + len(part)] == part for i in range(len(route)))


def test_through_the_lobby_in_the_morning_around_it_at_lunch(planner: Planner) -> None:
    morning = planner.plan("O1", "O4", WED.replace(hour=9))
    lunch = planner.plan("O1", "O4", WED.replace(hour=12))
    assert contains(morning.arcs, LOBBY_WAY) and not set(BYPASS) & set(morning.arcs)
    assert contains(lunch.arcs, BYPASS) and not {a for a in lunch.arcs if 10 <= a <= 21}
    assert morning.nodes[0] == "O1" and morning.nodes[-1] == "O4"
    assert morning.weights[12] < 1.2  # the plan carries the weights of its own arcs
    lunch_w, _ = planner.situation_weights(WED.replace(hour=12), "O4", 5)
    assert lunch_w[12] > 3.5  # the lobby arc it avoided, coming from corridor A
    saturday = planner.plan("O1", "O4", datetime(2025, 3, 15, 12))
    assert contains(saturday.arcs, LOBBY_WAY)


def test_without_a_lookup_the_shortest_way(planner: Planner) -> None:
    plain = Planner(planner.world, None, speed_cm_s=35.0)
    route = plain.plan("O1", "O4", WED.replace(hour=12))
    assert contains(route.arcs, LOBBY_WAY)
    assert route.expected_s == pytest.approx(
        sum(planner.world.arcs[a].length for a in route.arcs) * 100 / 35.0
    )


def dijkstra_costs(planner: Planner, when: datetime, goal: str) -> dict[tuple[str, int], float]:
    """Least cost to the goal from every (node, arc arrived by) state, each arc priced with the
    arc before it: a plain Dijkstra backwards over states, independent of the planner's A*."""
    world = planner.world
    price = {
        p: planner.arc_costs(planner.situation_weights(when, goal, p)[0]) for p in [-1, *world.arcs]
    }
    into: dict[str, list[tuple[int, str]]] = {}  # node -> (arc, node it comes from)
    for a in world.arcs.values():
        into.setdefault(a.v, []).append((a.id, a.u))
        into.setdefault(a.u, []).append((a.id, a.v))
    best: dict[tuple[str, int], float] = {}
    heap = [(0.0, goal, p) for p in [-1, *(arc for arc, _ in into[goal])]]
    while heap:
        c, node, came_by = heapq.heappop(heap)
        if (node, came_by) in best:
            continue
        best[(node, came_by)] = c
        # the state (node, came_by) is reached from (prev, q) by arc came_by, priced with q
        if came_by < 0:
            continue
        a = world.arcs[came_by]
        prev = a.u if a.v == node else a.v
        for q in [-1, *(arc for arc, _ in into[prev])]:  # arcs that can arrive at prev
            if q != came_by and (prev, q) not in best:
                heapq.heappush(heap, (c + price[q][came_by], prev, q))
    return best


@pytest.mark.parametrize("hour", [9, 12])
def test_heuristic_is_admissible(planner: Planner, hour: int) -> None:
    when = WED.replace(hour=hour)
    for goal in ("O4", "O8", "N2", "A0"):
        h = planner.heuristic(goal, planner.weight_floor(when, goal))
        exact = dijkstra_costs(planner, when, goal)
        assert all(h[n] <= c + 1e-9 for (n, _), c in exact.items())
        assert h[goal] == 0.0


@pytest.mark.parametrize("hour", [9, 12])
def test_astar_cost_equals_dijkstra(planner: Planner, hour: int) -> None:
    when = WED.replace(hour=hour)
    stops = ["A0", "O1", "O3", "O4", "O6b", "O7", "O8", "N2", "B4"]
    for start, goal in itertools.permutations(stops, 2):
        plan = planner.plan(start, goal, when)
        assert plan.expected_s == pytest.approx(dijkstra_costs(planner, when, goal)[(start, -1)])
        assert plan.expected_s == pytest.approx(planner.route_cost(plan.arcs, when, goal))
        assert plan.arcs == planner.plan_route(planner.world, start, goal, when)


def test_each_arc_is_priced_with_the_arc_before_it(planner: Planner) -> None:
    when = WED.replace(hour=9)
    plan = planner.plan("O1", "O4", when)
    for arc, prior in zip(plan.arcs, [-1, *plan.arcs[:-1]], strict=True):
        w, _ = planner.situation_weights(when, "O4", prior)
        assert plan.weights[arc] == w[arc]


def test_bad_requests_raise_no_route(planner: Planner) -> None:
    with pytest.raises(NoRoute, match="no node 'X1'"):
        planner.plan("O1", "X1", WED)
    other = dataclasses.replace(load_world("wean-lobby"), hash="0" * 16)
    with pytest.raises(NoRoute, match="planner built for world"):
        planner.plan_route(other, "O1", "O4", WED)


@pytest.fixture(scope="module")
def pooled_planners(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Planner]:
    dp = le.write_dataset(tmp_path_factory.mktemp("pooled"))
    train_stage(dp, TrainingSettings(min_events=25, seed=0), world=le.world())
    lookup = CostLookup.load(dp.costs)
    return {m: Planner(le.world(), lookup, speed_cm_s=35.0, mode=m) for m in MODES}


def test_modes_order_the_weights_by_their_uncertainty(pooled_planners: dict[str, Planner]) -> None:
    when = WED.replace(hour=9)
    w = {m: p.situation_weights(when, "O4", 5)[0] for m, p in pooled_planners.items()}
    assert all(w["explore"][a] <= w["mean"][a] <= w["cautious"][a] for a in w["mean"])
    gap = {a: w["cautious"][a] - w["mean"][a] for a in w["mean"]}
    assert gap[60] > max(gap[40], gap[2]) > 0  # never traversed: the least known
    with pytest.raises(SitcostError, match="planner mode 'bold'"):
        Planner(le.world(), None, mode="bold")


@pytest.mark.parametrize("mode", ["cautious", "explore"])
def test_every_mode_plans_least_cost_routes(pooled_planners: dict[str, Planner], mode: str) -> None:
    planner = pooled_planners[mode]
    for hour in (9, 12):
        when = WED.replace(hour=hour)
        for start, goal in itertools.permutations(["O1", "O4", "O8", "N2"], 2):
            plan = planner.plan(start, goal, when)
            exact = dijkstra_costs(planner, when, goal)
            assert plan.expected_s == pytest.approx(exact[(start, -1)])
            h = planner.heuristic(goal, planner.weight_floor(when, goal))
            assert all(h[n] <= c + 1e-9 for (n, _), c in exact.items())


# --- one-way arcs of an imported site --------------------------------------------------------


def test_planner_keeps_one_way_arcs_one_way() -> None:
    world = one_way_site()
    assert world.arcs[7].oneway and not world.arcs[8].oneway
    p = Planner(world, None)
    when = datetime(2024, 3, 4, 12, 0)
    assert p.plan("1", "2", when).arcs == [7]
    assert p.plan("2", "1", when).arcs == [8, 10]  # the long way round, never against arc 7


@pytest.mark.parametrize("mode", list(MODES))
def test_plans_read_the_lookup_as_situation_weights_does(
    planner: Planner, pooled_planners: dict[str, Planner], mode: str
) -> None:
    # plan() reads weights per arc from the lookup's arrays and prices the arcs whose trees
    # never split on the prior arc from one situation: the same weights and fallbacks as the
    # dict of every arc for each prior arc
    for p in (Planner(planner.world, planner.lookup, 35.0, mode), pooled_planners[mode]):
        free = p._prior_free
        assert free and free != set(p.world.arcs)  # both kinds of arc are checked
        for hour in (9, 12):
            when = WED.replace(hour=hour)
            first = p.situation_weights(when, "O4", -1)[0]
            for prior in [-1, None, 5, 12, *p.world.arcs]:
                w, fb = p.situation_weights(when, "O4", prior)
                got = p.arc_weights(when, "O4", prior)
                assert all(got.weight(a) == w[a] for a in p.world.arcs)
                assert got.fallbacks(list(p.world.arcs)) == fb
                assert all(w[a] == first[a] for a in free)
            for start, goal in itertools.permutations(["O1", "O4", "O8", "N2"], 2):
                plan = p.plan(start, goal, when)
                assert plan.weights == {
                    a: p.situation_weights(when, goal, q)[0][a]
                    for a, q in zip(plan.arcs, [-1, *plan.arcs[:-1]], strict=True)
                }
                assert plan.fallbacks == {
                    a: p.situation_weights(when, goal, q)[1][a]
                    for a, q in zip(plan.arcs, [-1, *plan.arcs[:-1]], strict=True)
                    if a in p.situation_weights(when, goal, q)[1]
                }
