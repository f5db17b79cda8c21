"""The learning report's parts on real traces: oracle weights, held-out errors, task runs."""

from __future__ import annotations

from datetime import date, datetime
from pathlib import Path

import numpy as np
import orjson
import polars as pl
import pytest

from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.model import clock
from pipeline.model.costs import CostLookup
from pipeline.model.datasets import RunSpec
from pipeline.model.planner import Planner
from pipeline.model.settings import TrainingSettings
from pipeline.model.world import World, load_world
from pipeline.stages.simulate import run_draws, simulate_run, simulate_trace
from pipeline.studies.evaluate import all_true_events, true_events, truth_rows
from pipeline.studies.learning import (
    ORDER,
    OraclePlanner,
    StaticPlanner,
    active_rules,
    adjusted_rows,
    arc_means,
    benefit_tasks,
    captured,
    every_planned_route,
    expected_slowdowns,
    gain_ci,
    heldout_errors,
    learning_report,
    parse_report,
    planned_routes,
    route_controls,
    route_travel_times,
    schedule_weights,
    share_ci,
    split_traces,
    travel_times,
    true_model,
)
from pipeline.wiring.run import Settings, process_traces
from pipeline.wiring.shells import train_stage


@pytest.fixture(scope="module")
def trained(small_dataset: DataPaths) -> DataPaths:
    train_stage(small_dataset, TrainingSettings(min_events=5))
    return small_dataset


def test_schedule_weights_follow_the_world() -> None:
    world = load_world("wean-lobby")
    lunch = schedule_weights(world, datetime(2024, 3, 6, 12, 15))  # a Wednesday
    sat = schedule_weights(world, datetime(2024, 3, 9, 12, 15))
    lobby = [a.id for a in world.arcs.values() if a.type == "lobby"]
    assert all(lunch[a] == 4.0 for a in lobby) and all(sat[a] == 1.0 for a in lobby)
    assert all(lunch[a] == 1.0 for a in world.arcs if a not in lobby)


def test_active_rules_are_rule_active_at_local_time() -> None:
    world = load_world("wean-lobby")
    start = clock.utc_ns(datetime(2024, 3, 8, 9, 59, 58), world.timezone)  # a Friday
    t_ns = start + np.arange(0, 4 * 86400, 997, dtype=np.int64) * 1_000_000_000
    got = active_rules(world, t_ns)
    want = [
        [r.active(clock.local_datetime(int(t), world.timezone)) for r in world.schedule]
        for t in t_ns
    ]
    assert got.tolist() == want and got.any() and not got.all()  # DST starts on the Sunday


def test_oracle_routes_around_the_lobby_at_lunch_only(trained: DataPaths) -> None:
    world = dataset_world(trained)
    truth = pl.concat(
        [
            true_events(trained, p.name.removeprefix("trace="))
            for p in sorted(trained.truth.glob("trace=*"))
        ]
    )
    assert pl.concat(all_true_events(trained)).equals(truth)  # compacted = staging
    model = true_model(world, truth_rows(trained), str(trained.root))
    assert model.fixed and all(w > 0.5 for w in model.weights(datetime(2024, 3, 6, 9)).values())
    oracle = OraclePlanner(world, model)
    lunch = oracle.plan("O1", "O4", datetime(2024, 3, 6, 12, 15)).arcs
    morning = oracle.plan("O1", "O4", datetime(2024, 3, 6, 9, 15)).arcs
    assert {50, 51, 52, 53} <= set(lunch) and 12 in morning


def _processed(root: Path, runs: list[RunSpec]) -> DataPaths:
    raw = root / "raw"
    for run in runs:
        simulate_trace(run, raw)
    dp = DataPaths(root)
    process_traces(dp, sorted(raw.glob("*.mcap")), Settings(), jobs=1, progress=False)
    return dp


def _clear_weights(world: World, truth: pl.DataFrame) -> dict[int, float]:
    """The earlier oracle's base: per-arc mean true weight of traversals while no schedule rule
    was slowing the arc (priced x the schedule's product, it slowed turns and junctions too)."""
    mid = ((truth["entry_ns"] + truth["exit_ns"]) // 2).to_list()
    clear = [
        schedule_weights(world, clock.local_datetime(t, world.timezone))[a] == 1.0
        for t, a in zip(mid, truth["arc"].to_list(), strict=True)
    ]
    g = (
        truth.filter(pl.Series(clear) & (pl.col("kind") == "traversal"))
        .group_by("arc")
        .agg(pl.col("weight").mean())
    )
    return dict(zip(g["arc"].to_list(), g["weight"].to_list(), strict=True))


def test_true_model_prices_a_crowded_arc_as_the_simulator_runs_it(tmp_path: Path) -> None:
    # the same runs (same seeds: the same true paths) at 08:00 and inside the lunch crowd
    def runs(start: datetime) -> list[RunSpec]:
        stops = [("O1", "O7", "O4"), ("O7", "O8", "O1"), ("O5", "O7", "O1")]
        return [
            RunSpec(f"t-{i}", "test", "wean-lobby", 100 + i, start, stops=stops[i % 3])
            for i in range(9)
        ]

    clear = _processed(tmp_path / "clear", runs(datetime(2024, 3, 6, 8)))
    crowd = _processed(tmp_path / "crowd", runs(datetime(2024, 3, 6, 11, 40)))
    world = dataset_world(clear)
    lunch = datetime(2024, 3, 6, 12, 15)
    crowded = [a for a, w in schedule_weights(world, lunch).items() if w > 1.0]
    model = true_model(world, truth_rows(clear), str(clear.root))  # learnt at 08:00 only
    seen = pl.concat(all_true_events(crowd)).filter(pl.col("kind") == "traversal")
    assert int(seen["exit_ns"].to_numpy().max()) < clock.utc_ns(
        datetime(2024, 3, 6, 13, 30), world.timezone
    )
    sim = seen.group_by("arc").agg(pl.col("weight").mean(), pl.len())
    sim = sim.filter(pl.col("arc").is_in(crowded))
    assert sim.height >= 4
    old = _clear_weights(world, pl.concat(all_true_events(clear)))
    new = model.weights(lunch)
    for arc, w, _ in sim.iter_rows():
        # same paths, only slower steps: the split model is the simulator's mean but for a
        # junction where an obstructed arc meets a crowded one (min of products), while the
        # whole clear weight x 4 also slows the turns and the junction cells
        assert new[arc] == pytest.approx(w, rel=0.01)
        assert old[arc] * 4.0 > w * 1.05
    at_eight = model.weights(datetime(2024, 3, 6, 8))
    assert {a: at_eight[a] for a in old} == pytest.approx(old, rel=1e-9)  # no rule: the mean


def test_heldout_split_and_errors(trained: DataPaths) -> None:
    training = db.query(trained, "training_set", min_events=5, half_life_days=None)
    fit_on, held = split_traces(sorted(training["trace"].unique().to_list()), 0.34, seed=1)
    assert set(fit_on).isdisjoint(held) and len(held) == 2
    got = heldout_errors(training, dataset_world(trained), holdout=0.34, seed=1, folds=3)
    assert got["heldout_traversals"] > 0
    for name in ("trees", "arc_mean", "hour_of_week_mean"):
        assert got[name]["mae"] > 0 and got[name]["rmse"] >= got[name]["mae"]
    assert set(got["by_arc_type"]) <= {"corridor", "door", "lobby", "room"}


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


def test_learning_report_on_real_traces(trained: DataPaths) -> None:
    report = learning_report(trained, tasks=4, curve=(3,), jobs=1, folds=3, repeats=1)
    assert parse_report(orjson.loads(orjson.dumps(report)), "x") == report
    assert report["training"]["min_events"] == 5  # what `train` used, read from the lookup
    assert report["summary"]["ours"]["traces"] == 6
    assert report["summary"]["paper"]["traces"] == 651
    assert [r["rule"] for r in report["findings"]["schedule"]] == [
        "lunch crowd",
        "morning coffee",
        "afternoon coffee",
    ]
    # a weekday rule is also read at the same time on a day it does not hold (Saturday)
    lunch = report["findings"]["schedule"][0]
    inside, other = (datetime.fromisoformat(lunch[k]["when"]) for k in ("inside", "other_day"))
    assert other.weekday() == 5 and other.time() == inside.time()
    b = report["planning_benefit"]
    assert [r["planner"] for r in b["simulation"]["rows"]] == list(ORDER)
    assert b["true_model"]["tasks"] == 16 and b["simulation"]["tasks"] == 4
    oracle = next(r for r in b["true_model"]["rows"] if r["planner"] == "oracle")
    default = next(r for r in b["true_model"]["rows"] if r["planner"] == "default")
    assert oracle["mean_travel_s"] <= default["mean_travel_s"]
    assert [p["traces"] for p in report["learning_curve"]] == [3, 6]
    with pytest.raises(SitcostError, match="not a sitcost-learning"):
        parse_report({"planning_benefit": {}}, "old.json")


def test_share_intervals_resample_tasks() -> None:
    rng = np.random.default_rng(0)
    oracle = rng.normal(100, 10, 400)
    default = oracle + 10 + rng.normal(0, 1, 400)
    half = oracle + 5 + rng.normal(0, 1, 400)
    got = share_ci(default, half, oracle, repeats=2, seed=0)
    share, ci = got["share"], got["ci95"]
    assert share is not None and share == pytest.approx(0.5, abs=0.02)
    assert ci is not None and ci[0] < share < ci[1]
    assert ci[1] - ci[0] < 0.05  # common random numbers: a narrow interval
    assert share_ci(oracle, half, oracle, repeats=1, seed=0) == {"share": None, "ci95": None}
    gain = gain_ci(default, oracle, repeats=2, seed=0)
    assert gain["resolved"] and gain["seconds"] == pytest.approx(10.0, abs=0.2)
    assert gain["ci95"][0] < gain["seconds"] < gain["ci95"][1]


def test_a_gain_within_noise_is_not_resolved() -> None:
    """A dataset whose oracle saves nothing (the depot's 0.01 s): every share is a ratio of
    noise, and the gain says so."""
    rng = np.random.default_rng(3)
    default = rng.normal(120, 15, 2000)
    oracle = default + rng.normal(0, 5, 2000)  # same routes up to noise: no gain at all
    gain = gain_ci(default, oracle, repeats=2, seed=0)
    assert not gain["resolved"] and gain["ci95"][0] < 0 < gain["ci95"][1]
    # no run noise (the true model): a sure gain of 6 ms per 62 s trip is still none to share
    trip = rng.uniform(40, 80, 4000)
    gain = gain_ci(trip + 0.006, trip, repeats=1, seed=0)
    assert gain["ci95"][0] > 0 and gain["of_trip"] < 1e-3 and not gain["resolved"]


def _oracle(dp: DataPaths) -> OraclePlanner:
    world = dataset_world(dp)
    return OraclePlanner(world, true_model(world, truth_rows(dp), str(dp.root)))


def test_shared_routes_are_simulated_once_with_the_same_times(trained: DataPaths) -> None:
    world = dataset_world(trained)
    tasks = benefit_tasks(world, 6, date(2024, 3, 4), seed=3, repeats=2)
    planners = {"default": Planner(world, None), "oracle": _oracle(trained)}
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


def test_the_control_variate_has_its_exact_mean_on_real_runs(trained: DataPaths) -> None:
    world = dataset_world(trained)
    oracle = _oracle(trained)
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


def _synthetic(
    rng: np.random.Generator, m: dict[str, np.ndarray], repeats: int
) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Runs y = task mean + 2 x (c - E[c]) + noise, c - E[c] of each planner's own route."""
    n = m["default"].size
    times, controls = {}, {}
    for k, mean in m.items():
        dev = rng.normal(0, 8, n * repeats)
        expected = np.repeat(mean, repeats)
        times[k] = expected + 2.0 * dev + rng.normal(0, 3, n * repeats)
        controls[k] = (expected + dev, expected)
    return times, controls


def test_the_adjusted_share_is_unbiased_and_narrower_on_a_known_answer() -> None:
    rng = np.random.default_rng(1)
    n, repeats = 300, 2
    base = rng.uniform(100, 200, n)
    m = {"default": base + 10.0, "learned": base + 4.0, "oracle": base}  # share 0.6 exactly
    plain, adjusted, widths, betas = [], [], [], []
    for rep in range(60):
        times, controls = _synthetic(rng, m, repeats)
        rows, adj, gain = adjusted_rows(times, controls, repeats, seed=rep)
        assert gain["resolved"] and gain["ci95"][0] < gain["seconds"] < gain["ci95"][1]
        learned = next(r for r in rows if r["planner"] == "learned")["share"]
        raw = share_ci(times["default"], times["learned"], times["oracle"], repeats, seed=rep)
        assert learned["share"] is not None and raw["share"] is not None
        assert learned["ci95"] is not None and raw["ci95"] is not None
        adjusted.append(learned["share"])
        plain.append(raw["share"])
        widths.append((learned["ci95"][1] - learned["ci95"][0], raw["ci95"][1] - raw["ci95"][0]))
        betas.append(adj["beta"])
    se = np.std(adjusted, ddof=1) / np.sqrt(len(adjusted))
    assert abs(np.mean(adjusted) - 0.6) < 3 * se  # unbiased within Monte Carlo error
    assert np.std(adjusted) < 0.5 * np.std(plain)  # the control's share of the noise is gone
    w = np.array(widths)
    assert np.all(w[:, 0] < w[:, 1])
    assert np.mean(betas) == pytest.approx(2.0, abs=0.1)  # the slope the runs were made with


def test_planners_plan_the_same_routes_in_workers_and_alone(trained: DataPaths) -> None:
    world = dataset_world(trained)
    lookup = CostLookup.load(trained.costs)
    tasks = benefit_tasks(world, 30, date(2024, 3, 4), seed=4, repeats=2)
    planners = {
        "default": Planner(world, None),
        "oracle": _oracle(trained),
        "learned": Planner(world, lookup),
        "cautious": Planner(world, lookup, mode="cautious"),
    }
    alone = {  # each planner by itself, every task planned afresh (no shared situations)
        k: [tuple(p.plan(t.start, t.goal, t.when).arcs) for t in tasks] for k, p in planners.items()
    }
    assert every_planned_route(planners, tasks, jobs=2) == alone
    assert {k: planned_routes(p, tasks) for k, p in planners.items()} == alone
    assert len(set(alone["oracle"])) > 1  # the tasks go different ways
