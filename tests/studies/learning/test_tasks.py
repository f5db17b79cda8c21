"""Benefit tasks on real traces: common random numbers, shared runs, planning in workers, the control variate."""

from __future__ import annotations

from datetime import date

import numpy as np
import orjson
import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.model.costs import CostLookup
from pipeline.model.datasets import RunSpec
from pipeline.model.planner import Planner
from pipeline.stages.simulate import run_draws, simulate_run
from pipeline.studies.learning.baselines import StaticPlanner, arc_means
from pipeline.studies.learning.stats import captured
from pipeline.studies.learning.tasks import (
    benefit_tasks,
    every_planned_route,
    expected_slowdowns,
    planned_routes,
    route_controls,
    route_travel_times,
    travel_times,
)
from pipeline.studies.learning.truth import OraclePlanner


def test_task_runs_use_common_random_numbers(trained: DataPaths) -> None:
    world = dataset_world(trained)
    tasks = benefit_tasks(world, 3, date(2024, 3, 4), seed=2, repeats=2)
    assert len(tasks) == 6 and len({t.seed for t in tasks}) == 6
    training = db.query(trained, "training_set", min_events=5, half_life_days=None)
    a = travel_times(Planner(world, None), tasks, jobs=1)
    b = travel_times(StaticPlanner(world, {k: 1.0 for k in arc_means(training)}), tasks, jobs=1)
    assert np.all(a > 0) and np.array_equal(a, b)  # same routes, same seeds: same times
    learned = travel_times(Planner(world, CostLookup.load(trained.costs)), tasks, jobs=2)
    assert learned.shape == a.shape and np.all(learned > 0)
    assert captured(np.array([10.0]), np.array([8.0]), np.array([6.0])) == 0.5
    assert captured(np.array([10.0]), np.array([8.0]), np.array([10.0])) is None


def test_shared_routes_are_simulated_once_with_the_same_times(
    trained: DataPaths, oracle: OraclePlanner
) -> None:
    world = dataset_world(trained)
    tasks = benefit_tasks(world, 6, date(2024, 3, 4), seed=3, repeats=2)
    planners = {"default": Planner(world, None), "oracle": oracle}
    routes = {k: planned_routes(p, tasks) for k, p in planners.items()}
    done: dict[tuple[int, tuple[int, ...]], float] = {}
    got = route_travel_times(world, tasks, routes, jobs=1, done=done)
    distinct = {(t.seed, r) for rs in routes.values() for t, r in zip(tasks, rs, strict=True)}
    assert set(done) == distinct  # one simulated run per distinct (seed, route)
    for k, p in planners.items():  # the same figures as runs the planner plans itself
        for i, t in enumerate(tasks[:4]):
            run = RunSpec("own", "benefit", world.name, t.seed, t.when, stops=(t.start, t.goal))
            sim = simulate_run(run, plan_route=p.plan_route)
            assert got[k][i] == (sim.steps[-1].t_ns - sim.steps[0].t_ns) / 1e9
        assert np.array_equal(got[k], travel_times(p, tasks, jobs=2))


def test_the_control_variate_has_its_exact_mean_on_real_runs(
    trained: DataPaths, oracle: OraclePlanner
) -> None:
    world = dataset_world(trained)
    tasks = benefit_tasks(world, 40, date(2024, 3, 4), seed=5, repeats=2)
    routes = {"default": planned_routes(Planner(world, None), tasks)}
    control, expected = route_controls(oracle, tasks, routes)["default"]
    dev = control - expected
    # E[c - E[c]] = 0 run by run: the mean deviation is within 3 standard errors of 0
    assert abs(dev.mean()) < 3 * dev.std(ddof=1) / np.sqrt(dev.size)
    assert dev.std() > 0 and np.all(expected > 0)
    # the control is priced with the run's own draws: its speed and obstacles as simulated
    t = tasks[0]
    sim = simulate_run(RunSpec("c", "benefit", world.name, t.seed, t.when, stops=(t.start, t.goal)))
    draws = run_draws(world, np.random.Generator(np.random.PCG64(t.seed)))
    assert float(sim.meta.extra["commanded_speed_cm_s"]) == draws.speed_cm_s
    assert orjson.loads(sim.meta.extra["obstacles"]) == {
        str(a): s for a, s in draws.obstacles.items()
    }
    slow = expected_slowdowns(world)
    ro = world.random_obstacles
    assert sum(slow.values()) - len(slow) == pytest.approx(
        ro.count * ((ro.slowdown[0] + ro.slowdown[1]) / 2 - 1)
    )
    times = travel_times(Planner(world, None), tasks, jobs=1)
    assert np.corrcoef(times, dev)[0, 1] > 0  # slower draws, slower runs


def test_planners_plan_the_same_routes_in_workers_and_alone(
    trained: DataPaths, oracle: OraclePlanner
) -> None:
    world = dataset_world(trained)
    lookup = CostLookup.load(trained.costs)
    tasks = benefit_tasks(world, 30, date(2024, 3, 4), seed=4, repeats=2)
    planners = {
        "default": Planner(world, None),
        "oracle": oracle,
        "learned": Planner(world, lookup),
        "cautious": Planner(world, lookup, mode="cautious"),
    }
    alone = {  # each planner by itself, every task planned afresh (no shared situations)
        k: [tuple(p.plan(t.start, t.goal, t.when).arcs) for t in tasks] for k, p in planners.items()
    }
    assert every_planned_route(planners, tasks, jobs=2) == alone
    assert {k: planned_routes(p, tasks) for k, p in planners.items()} == alone
    assert len(set(alone["oracle"])) > 1  # the tasks go different ways
