"""The replayed route server on the windows gives our planner's routes, and the routes by
window say which routes change when and what each window is worth."""

from __future__ import annotations

from datetime import datetime

import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import dataset_world
from pipeline.interfaces.nav2_routes import check_instants, routes_by_window, task_nodes
from pipeline.interfaces.nav2_windows import LiveExport, export_windows
from pipeline.model import clock
from pipeline.model.costs import CostLookup
from tests.interfaces.test_nav2_windows import site

S = 1_000_000_000


@pytest.fixture(scope="module")
def week(live_dataset: DataPaths) -> tuple[LiveExport, CostLookup]:
    world = dataset_world(live_dataset)
    lookup = CostLookup.load(live_dataset.costs)
    t0 = clock.utc_ns(datetime(2024, 3, 4), world.timezone)
    t1 = clock.utc_ns(datetime(2024, 3, 11), world.timezone)
    return export_windows(world, lookup, t0, t1, 35.0), lookup


def test_replay_routes_are_our_planners(
    live_dataset: DataPaths, week: tuple[LiveExport, CostLookup]
) -> None:
    export, lookup = week
    got = check_instants(dataset_world(live_dataset), lookup, export, 35.0, n=1000, seed=3)
    assert got["instants"] == 1000 and got["max_rel_error"] <= 1e-3
    assert got["same_route"] >= 0.999 and got["same_cost"] == 1.0
    prior = got["prior_arc"]
    assert 0 <= prior["tasks_routed_otherwise"] <= 1000
    assert prior["share"] == prior["tasks_routed_otherwise"] / 1000
    assert prior["max_s_lost"] >= prior["mean_s_lost_when_otherwise"] >= 0.0


def test_routes_change_at_lunch_and_each_window_is_worth_its_seconds(
    live_dataset: DataPaths, week: tuple[LiveExport, CostLookup]
) -> None:
    export, _ = week
    world = dataset_world(live_dataset)
    got = routes_by_window(world, export)
    n = len(task_nodes(world))
    assert 0 < got["tasks"] <= n * (n - 1) and len(got["windows"]) == len(export.windows)
    assert got["route_changes"] == sum(len(w["changed"]) for w in got["windows"]) > 0
    assert got["windows"][0]["changed"] == []
    assert f"{got['route_changes']} route changes" in got["summary"]
    for w in got["windows"]:
        assert w["saved_s_per_task"] >= -1e-6  # a window's routes are its own costs' best
        assert (w["off_nominal"] == 0) == (w["saved_s_per_task"] == 0.0)
        assert (w["saved_vs_previous_s_per_task"] > 0) == bool(w["changed"])
    lunch = [w for w in got["windows"] if w["changed"] and 11 <= int(w["start"][11:13]) <= 13]
    assert lunch  # the lobby's crowd moves some routes around it


def test_where_no_route_changes_it_says_so(live_dataset: DataPaths) -> None:
    lookup = CostLookup.load(live_dataset.costs)  # knows none of this site's arcs
    export = export_windows(site((7, 8, 9)), lookup, 0, 3 * 86400 * S, 30.0)
    got = routes_by_window(site((7, 8, 9)), export)
    assert got["tasks"] > 0 and got["route_changes"] == 0
    assert all(w["saved_s_per_task"] == 0.0 for w in got["windows"])
    assert got["summary"].startswith("No route ever changes")
