"""The benefit study's tasks, their planned routes and simulated runs (in worker processes),
and each run's control variate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import date, datetime, timedelta

import numpy as np

from pipeline.core.workers import parallel_map
from pipeline.model.datasets import RunSpec
from pipeline.model.planner import Planner
from pipeline.model.world import World
from pipeline.stages.simulate import run_draws, simulate_run
from pipeline.studies.learning.truth import OraclePlanner


@dataclass(frozen=True)
class Task:
    start: str
    goal: str
    when: datetime
    seed: int


def benefit_tasks(
    world: World,
    n: int,
    first_day: date,
    seed: int,
    repeats: int = 3,
    times: list[datetime] | None = None,
) -> list[Task]:
    """Tasks between the world's stops, at times spread over the week as the robot's runs are.

    A task's time is one of ``times`` (the dataset's run starts; default: 07:00-19:00 every
    day) moved into the week from ``first_day``, plus up to an hour. Each task is run
    ``repeats`` times with different seeds (consecutive in the list): one run's sensor noise,
    missed turns and random obstacles vary its travel time more than a route choice does. The
    first k tasks of a call with n > k are those of the call with k.
    """
    rng = np.random.default_rng(seed)
    stops = list(world.tasks.stops)
    week0 = datetime.combine(first_day, datetime.min.time())
    out: list[Task] = []
    for i in range(n):
        a, b = rng.choice(len(stops), size=2, replace=False)
        if times:
            t = times[int(rng.integers(len(times)))]
            offset = timedelta(
                days=(t.weekday() - first_day.weekday()) % 7,
                hours=t.hour,
                minutes=t.minute + int(rng.integers(60)),
            )
        else:
            offset = timedelta(days=int(rng.integers(7)), minutes=int(rng.integers(420, 1140)))
        when = week0 + offset
        out.extend(
            Task(stops[int(a)], stops[int(b)], when, (seed * 100_003 + i) * 16 + r)
            for r in range(repeats)
        )
    return out


Route = tuple[int, ...]
RunKey = tuple[int, Route]  # (seed, route): all a task run's travel time depends on
Controls = dict[str, tuple[np.ndarray, np.ndarray]]  # planner -> (control, expectation) per run


@dataclass(frozen=True)
class _FixedRoute:
    """A RoutePlanner that drives one route, planned beforehand."""

    route: Route

    def __call__(self, world: World, start: str, goal: str, when: datetime) -> list[int]:
        return list(self.route)


_WORKER_WORLD: list[World] = []


def _set_world(world: World) -> None:
    _WORKER_WORLD[:] = [world]


def _route_travel(item: tuple[Task, Route]) -> float:
    task, route = item
    world = _WORKER_WORLD[0]
    run = RunSpec(
        trace="task",
        recipe="benefit",
        world=world.name,
        seed=task.seed,
        start=task.when,
        stops=(task.start, task.goal),
    )
    sim = simulate_run(run, plan_route=_FixedRoute(route))
    return (sim.steps[-1].t_ns - sim.steps[0].t_ns) / 1e9


def planned_routes(planner: Planner, tasks: list[Task]) -> list[Route]:
    """Each task's route as the planner plans it at the task's start (a task's runs share it)."""
    return every_planned_route({"planner": planner}, tasks)["planner"]


_PLAN_CHUNK = 25  # distinct tasks a worker plans per call (every_planned_route)
_TaskKey = tuple[str, str, datetime]  # (start, goal, when): all a plan depends on
_WORKER_PLANNERS: list[dict[str, Planner]] = []


def _set_planners(planners: dict[str, Planner]) -> None:
    _WORKER_PLANNERS[:] = [planners]


def _plan_tasks(keys: list[_TaskKey]) -> list[dict[str, Route]]:
    planners = _WORKER_PLANNERS[0]
    return [
        {k: tuple(p.plan(start, goal, when).arcs) for k, p in planners.items()}
        for start, goal, when in keys
    ]


def every_planned_route(
    planners: dict[str, Planner], tasks: list[Task], jobs: int = 1
) -> dict[str, list[Route]]:
    """planned_routes of every planner, in ``jobs`` processes (planning is deterministic: the
    same routes in any number). Each distinct task is planned by every planner in turn, so
    planners of one lookup in other modes meet its situations while the lookup still holds
    them (Planner.arc_weights)."""
    keys = list(dict.fromkeys((t.start, t.goal, t.when) for t in tasks))
    chunks = [keys[i : i + _PLAN_CHUNK] for i in range(0, len(keys), _PLAN_CHUNK)]
    got: dict[_TaskKey, dict[str, Route]] = {}
    planned = parallel_map(
        _plan_tasks, chunks, jobs, initializer=_set_planners, initargs=(planners,)
    )
    for chunk, routes in zip(chunks, planned, strict=True):
        got.update(zip(chunk, routes, strict=True))
    _WORKER_PLANNERS.clear()  # (set here when jobs <= 1)
    return {k: [got[(t.start, t.goal, t.when)][k] for t in tasks] for k in planners}


def route_travel_times(
    world: World,
    tasks: list[Task],
    routes: dict[str, list[Route]],
    jobs: int,
    done: dict[RunKey, float] | None = None,
) -> dict[str, np.ndarray]:
    """Simulated travel time (s) of every task run on every planner's route.

    A run is a function of its seed and its route alone (one leg, planned once at its start),
    so planners that choose the same route for a task share one simulated run, and so do later
    calls given the same ``done`` (filled here): the same figures as simulating each planner's
    runs, at the cost of the distinct routes only.
    """
    done = {} if done is None else done
    todo: dict[RunKey, tuple[Task, Route]] = {}
    for rs in routes.values():
        for t, r in zip(tasks, rs, strict=True):
            if (t.seed, r) not in done:
                todo[(t.seed, r)] = (t, r)
    got = parallel_map(
        _route_travel,
        list(todo.values()),
        jobs,
        initializer=_set_world,
        initargs=(world,),
        chunksize=64,
    )
    done.update(zip(todo, got, strict=True))
    return {
        k: np.array([done[(t.seed, r)] for t, r in zip(tasks, rs, strict=True)])
        for k, rs in routes.items()
    }


def travel_times(planner: Planner, tasks: list[Task], jobs: int) -> np.ndarray:
    """Actual simulated travel time (s) of every task with the routes of this planner."""
    routes = {"planner": planned_routes(planner, tasks)}
    return route_travel_times(planner.world, tasks, routes, jobs)["planner"]


def model_times(planner: Planner, oracle: OraclePlanner, tasks: list[Task]) -> np.ndarray:
    """Expected travel time (s) of each task's route under the true model (the oracle's costs).

    No execution noise: it tells route choice apart from what one run happens to meet.
    """
    return np.array(
        [
            oracle.route_cost(planner.plan(t.start, t.goal, t.when).arcs, t.when, t.goal)
            for t in tasks
        ]
    )


def expected_slowdowns(world: World) -> dict[int, float]:
    """Each arc's expected random-obstacle slowdown in one run: ``count`` of the eligible arcs
    are drawn without replacement, each with a uniform slowdown (simulate.random_obstacles)."""
    ro = world.random_obstacles
    eligible = {a for a in world.arcs if not ro.exclude.contains(world.arcs[a])}
    p = min(ro.count, len(eligible)) / len(eligible) if eligible else 0.0
    extra = p * ((ro.slowdown[0] + ro.slowdown[1]) / 2 - 1.0)
    return {a: 1.0 + extra if a in eligible else 1.0 for a in world.arcs}


def route_controls(
    oracle: OraclePlanner, tasks: list[Task], routes: dict[str, list[Route]]
) -> Controls:
    """The control variate of every simulated run of every planner: (control, its expectation),
    in seconds (``routes``: each planner's route of each task run).

    The control is the run's route priced under the true model at the run's own speed draw and
    with its own random obstacles, both recomputed from the run's seed (simulate.run_draws); the
    expectation is the same route priced at the expected inverse speed (uniform draw:
    ln(hi/lo)/(hi-lo)) and the expected slowdowns. It is exact: both draws are independent of
    each other and of the route, and the cost is linear in each.
    """
    world = oracle.world
    lo, hi = world.robot.speed_cm_s
    inv_speed = math.log(hi / lo) / (hi - lo) if hi > lo else 1.0 / lo
    slow = expected_slowdowns(world)
    draws = {t.seed: run_draws(world, np.random.Generator(np.random.PCG64(t.seed))) for t in tasks}
    true_w: dict[datetime, dict[int, float]] = {}
    for t in tasks:
        if t.when not in true_w:
            true_w[t.when] = oracle.situation_weights(t.when, t.goal, None)[0]
    out: Controls = {}
    for k, rs in routes.items():
        control, expected = [], []
        for t, arcs in zip(tasks, rs, strict=True):
            d, w = draws[t.seed], true_w[t.when]
            metres = [world.arcs[a].length * 100.0 * w[a] for a in arcs]  # s at 1 cm/s
            fixed = sum(world.arcs[a].blockage * world.arcs[a].recovery_s for a in arcs)
            obstructed = sum(m * d.obstacles.get(a, 1.0) for m, a in zip(metres, arcs, strict=True))
            control.append(obstructed / d.speed_draw + fixed)
            expected.append(
                sum(m * slow[a] for m, a in zip(metres, arcs, strict=True)) * inv_speed + fixed
            )
        out[k] = (np.array(control), np.array(expected))
    return out
