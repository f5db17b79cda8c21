"""Bags into the staging tables: particles to states, local time across DST, actions, bad bags,
and simulated Nav2 runs through every per-trace stage (wean-lobby, depot, the turtlebot3 site)."""

from __future__ import annotations

from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.errors import TraceError
from pipeline.core.paths import SHARED_DATA, DataPaths
from pipeline.formats.rosbag import REFERENCE, load_config, read_bag
from pipeline.model.datasets import RunSpec
from pipeline.model.pomdp import FORWARD, STOP, compile_world
from pipeline.model.poses import states_of
from pipeline.model.site import import_site
from pipeline.model.world import load_world
from pipeline.stages.ingest import ingest_trace
from pipeline.stages.ingest.bag import goal_nodes
from pipeline.stages.ingest.bag_beliefs import cloud_beliefs
from pipeline.stages.simulate import simulate_run
from pipeline.stages.simulate_bag import PARTICLES, bag_messages, simulate_bag
from pipeline.studies.evaluate import evaluate_recovery
from pipeline.wiring.run import Settings, process_traces, raw_files
from tests.nav2_bags import (
    NAVIGATE_TOPIC,
    T0,
    Bag,
    S,
    cloud,
    goal_event,
    odom,
    straight_run,
)


def _reason(dp: DataPaths, trace: str) -> tuple[str, bool]:
    r = tables.read_partition("rejects", dp.rejects, trace).row(0, named=True)
    return str(r["reason"]), bool(r["partial"])


def test_particles_are_binned_into_states_by_weight(tmp_path: Path) -> None:
    world = load_world("wean-lobby")
    model = compile_world(world)
    bag = Bag(custom={"sitcost.world": "wean-lobby"})
    # 60% of the weight at (3, 0) facing east, 30% at (4, 0.2) facing east, 10% at (3, 0)
    # facing north; a few featherweights below the logging threshold
    xs = [3.0, 3.1, 4.0, 2.9, 3.0, 5.0]
    ys = [0.0, -0.1, 0.2, 0.1, 0.0, 0.0]
    yaws = [0.0, 0.3, -0.2, 1.5, 1.6, 0.0]
    ws = [0.3, 0.3, 0.3, 0.05, 0.05, 1e-7]
    bag.add(T0, "/particle_cloud", cloud(T0, xs, ys, yaws, ws))
    bag.add(T0 + S, "/particle_cloud", cloud(T0 + S, [3.0], [0.0], [np.pi], [0.0]))
    bag.add(T0, "/odom", odom(T0, 0.0, 0.0, 0.0))
    contents = read_bag(bag.write_mcap(tmp_path / "b.mcap"), load_config())
    got = cloud_beliefs(model, contents, 2)
    east3 = int(states_of(model, np.array([3.0]), np.array([0.0]), np.array([0.0]))[0])
    north3 = int(states_of(model, np.array([3.0]), np.array([0.0]), np.array([np.pi / 2]))[0])
    east4 = int(states_of(model, np.array([4.0]), np.array([0.0]), np.array([0.0]))[0])
    west3 = int(states_of(model, np.array([3.0]), np.array([0.0]), np.array([np.pi]))[0])
    step0 = dict(got.filter(pl.col("step") == 0).select("state", "prob").iter_rows())
    assert step0 == pytest.approx({east3: 0.6, east4: 0.3, north3: 0.1}, abs=1e-6)
    # an all-zero cloud counts its particles evenly
    assert dict(got.filter(pl.col("step") == 1).select("state", "prob").iter_rows()) == {west3: 1.0}
    assert model.state_cell[east3] == model.state_cell[north3] != model.state_cell[east4]


def _dst_world(tmp_path: Path) -> Path:
    src = load_world("wean-lobby").source
    p = tmp_path / "lobby-madrid.yaml"
    p.write_text(
        src.replace("name: wean-lobby", "name: lobby-madrid") + "\ntimezone: Europe/Madrid\n"
    )
    return p


def test_local_time_comes_out_right_across_a_dst_change(tmp_path: Path) -> None:
    # 2024-03-31 in Europe/Madrid: 02:00 CET becomes 03:00 CEST at 01:00 UTC. A run from
    # 00:59:50 UTC to 01:00:02 UTC is at 01:59:50 and then 03:00:02 local.
    world = _dst_world(tmp_path)
    bag = straight_run(t0=T0 + 3590 * S, n=21, dt_s=0.6)
    bag.custom = {"sitcost.world": "dst"}  # a log names its world; the config says where
    dp = DataPaths(tmp_path / "data")
    dp.root.mkdir(parents=True)
    (dp.root / "rosbag.yaml").write_text(f"world: {world}\n")
    path = bag.write_rosbag2(dp.raw / "dst")
    m = ingest_trace(path, dp)
    assert m.status == "ok", m.reason
    steps = tables.read_partition("steps", dp.steps, "dst")
    tod = steps["time_of_day_s"].to_numpy()
    t = steps["t_ns"].to_numpy()
    before, after = t < T0 + 3600 * S, t >= T0 + 3600 * S
    assert before.any() and after.any()
    # local = UTC + 1 h before the change, + 2 h after: wall time jumps by an hour
    assert np.array_equal(tod[before], (t[before] // S - T0 // S) + 3600)
    assert np.array_equal(tod[after], (t[after] // S - T0 // S) + 7200)
    assert set(steps["day_of_week"].to_list()) == {0}  # a Sunday
    row = tables.read_partition("traces", dp.traces, "dst").row(0, named=True)
    assert row["start_ns"] == t[0] and "Europe/Madrid" in row["meta"]


def test_steps_actions_speed_and_goal_from_the_nav2_topics(tmp_path: Path) -> None:
    dp = DataPaths(tmp_path / "data")
    path = straight_run(n=30, step_m=0.25, dt_s=0.6).write_mcap(dp.raw / "east.mcap")
    assert ingest_trace(path, dp).status == "ok"
    steps = tables.read_partition("steps", dp.steps, "east")
    assert steps.height == 30 and steps["dt_s"][0] == 0.0
    assert np.allclose(steps["dt_s"][1:].to_numpy(), 0.6)
    actions = steps["action"].to_numpy()
    # soft action model: a forward at every moving step (0.25 m each), no turns
    assert actions[0] == STOP and (actions[1:] == FORWARD).all()
    # nominal speed: the commanded moving speed, cm/s
    assert np.allclose(steps["commanded_speed_cm_s"].to_numpy(), 25 / 0.6, atol=0.01)
    assert set(steps["goal"].to_list()) == {"A1"}  # nearest node of the goal pose (8, 0)
    assert (steps["observation"] == -1).all() and (steps["leg"] == 0).all()
    row = tables.read_partition("traces", dp.traces, "east").row(0, named=True)
    # the motion model advances a cell on a forward with the share of a metre the step covers
    assert '"advance":[0.75,0.25,0.0]' in row["noise"]


def test_legs_and_goals_from_navigate_to_pose_action_goals(tmp_path: Path) -> None:
    dp = DataPaths(tmp_path / "data")
    bag = straight_run(n=30, step_m=0.25, dt_s=0.6)  # /goal_pose (8, 0) at T0: not used
    for t, kind, seq, x in ((T0, 0, 1, 0.0), (T0 + 9 * S, 1, 2, 12.0), (T0 + 9 * S, 0, 2, 12.0)):
        bag.add(t, NAVIGATE_TOPIC, goal_event(t, kind, seq, x, 0.0))
    path = bag.write_mcap(dp.raw / "acts.mcap")
    assert ingest_trace(path, dp).status == "ok"
    steps = tables.read_partition("steps", dp.steps, "acts")
    world = load_world("wean-lobby")
    want = goal_nodes(world, np.array([0.0, 12.0]), np.zeros(2), np.array([-1, -1]), "x")
    leg = steps["leg"].to_numpy()
    secs = (steps["t_ns"].to_numpy() - T0) / S
    assert (leg == (secs >= 9).astype(int)).all() and leg[-1] == 1  # the second goal at 9 s
    assert steps["goal"].to_list() == [want[i] for i in leg]
    assert want[0] != want[1]


def test_route_goals_name_graph_nodes_by_their_nav2_ids() -> None:
    depot = load_world("depot")
    nan = np.full(3, np.nan)
    # 24 is a node of the depot graph; 33 sits on 6 and was merged into it (an alias)
    assert goal_nodes(depot, nan, nan, np.array([24, 33, 6]), "b") == ["24", "6", "6"]
    with pytest.raises(TraceError, match=r"^b: route goal names graph node 999, not in the world"):
        goal_nodes(depot, nan[:1], nan[:1], np.array([999]), "b")


def test_a_gaussian_over_states_where_no_cloud_was_recorded(tmp_path: Path) -> None:
    dp = DataPaths(tmp_path / "data")
    path = straight_run(n=8, with_cloud=False).write_mcap(dp.raw / "amcl.mcap")
    assert ingest_trace(path, dp).status == "ok"
    b = tables.read_partition("beliefs", dp.beliefs, "amcl")
    model = compile_world(load_world("wean-lobby"))
    sums = b.group_by("step").agg(pl.col("prob").sum(), pl.len())
    assert (sums["prob"] - 1).abs().max() < 1e-3  # type: ignore[operator]
    assert int(sums["len"].max()) > 1  # type: ignore[arg-type]  # spread over neighbouring states between cell centres
    top = b.sort(["step", "prob"], descending=[False, True]).unique("step", keep="first")
    cells = model.state_cell[top.sort("step")["state"].to_numpy()]
    # the robot at x = 0, .25, (.5: a tie), .75, 1.0: the nearest cell's states come first
    assert list(model.cell_xy[cells[[0, 1, 3, 4]], 0]) == [0, 0, 1, 1]
    row = tables.read_partition("traces", dp.traces, "amcl").row(0, named=True)
    assert '"belief_from":"amcl_pose"' in row["meta"]


@pytest.mark.parametrize(
    ("case", "fault", "partial"),
    [
        ("clock_back", "clock jump: /particle_cloud stamp goes back", True),
        ("odom_gap", "clock jump: odometry stamps skip", True),
        ("sim_time", "not UTC (simulated time?)", False),
        ("no_world", "no world for this bag", False),
        ("no_cmd_vel", "lacks /cmd_vel and no nominal_speed_m_s", False),
        ("truncated", "truncated", True),
    ],
)
def test_bad_bags_are_set_aside_with_a_one_line_reason(
    tmp_path: Path, case: str, fault: str, partial: bool
) -> None:
    t0 = 5 * S if case == "sim_time" else T0
    bag = straight_run(t0=t0, n=120)
    if case == "clock_back":
        t = T0 + 50 * S  # a second cloud far in the past
        bag.add(T0 + 40 * S, "/particle_cloud", cloud(T0 - 100 * S, [1.0], [0.0], [0.0], [1.0]))
        del t
    if case == "odom_gap":
        bag.msgs = [
            m for m in bag.msgs if not (m[1] == "/odom" and T0 + 20 * S < m[0] < T0 + 60 * S)
        ]
    if case == "no_world":
        bag.custom = {}
    if case == "no_cmd_vel":
        bag.msgs = [m for m in bag.msgs if m[1] != "/cmd_vel"]
    dp = DataPaths(tmp_path / "data")
    path = bag.write_mcap(dp.raw / f"{case}.mcap")
    if case == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    m = ingest_trace(path, dp)
    reason, is_partial = _reason(dp, case)
    assert fault in reason and reason.startswith(f"raw/{case}.mcap") and "\n" not in reason
    assert is_partial == partial
    assert m.status == ("partial" if partial else "rejected")
    if partial:  # salvaged: the readable prefix is there
        steps = tables.read_partition("steps", dp.steps, case)
        assert 2 <= steps.height < 120
        assert tables.read_partition("traces", dp.traces, case)["partial"][0]


def _short_run(world: str, stops: tuple[str, ...], trace: str, start: datetime) -> RunSpec:
    return RunSpec(trace=trace, recipe="test", world=world, seed=11, start=start, stops=stops,
                   output="rosbag2")  # fmt: skip


def test_simulated_bags_are_byte_identical(tmp_path: Path) -> None:
    run = _short_run("wean-lobby", ("O1", "O2"), "lobby-0", datetime(2024, 3, 6, 12, 0))
    a = simulate_bag(run, tmp_path / "a")
    b = simulate_bag(run, tmp_path / "b", "rosbag2")
    for name in ("metadata.yaml", "lobby-0.mcap"):
        assert (a / name).read_bytes() == (b / name).read_bytes()


def _processed(tmp_path: Path, runs: list[RunSpec]) -> DataPaths:
    dp = DataPaths(tmp_path / "data")
    for r in runs:
        simulate_bag(r, dp.raw, r.output)
    worlds = {r.world for r in runs if Path(r.world).suffix}  # a bag names no path: the config
    if worlds:
        (dp.root / "rosbag.yaml").write_text(f"world: {worlds.pop()}\n")
    ran = process_traces(dp, raw_files(dp.raw), Settings(), jobs=1, progress=False)
    assert {m.status for m in ran} == {"ok"}, [m.reason for m in ran if m.status != "ok"]
    return dp


def test_a_simulated_nav2_run_goes_through_every_stage(tmp_path: Path) -> None:
    runs = [
        _short_run("wean-lobby", ("O1", "O2", "O3"), "lobby-0", datetime(2024, 3, 6, 12, 0)),
        replace(
            _short_run("wean-lobby", ("O2", "O1"), "lobby-1", datetime(2024, 3, 6, 9, 0)),
            output="ros2-mcap",
        ),
    ]
    dp = _processed(tmp_path, runs)
    report = evaluate_recovery(dp)
    assert report["traces"] == 2 and report["true_traversals"] >= 8
    for method in ("viterbi_majority", "naive"):
        assert report[method]["f1"] >= 0.95, report
        assert report[method]["median_weight_error"] <= 0.10, report
    events = pl.read_parquet(dp.events / "trace=*" / "part-0.parquet", hive_partitioning=True)
    # situation of the lunch-time run in local time (UTC world): around 12:00 on a Wednesday
    lunch = events.filter(pl.col("trace") == "lobby-0")
    assert lunch["ct_s"].to_numpy().min() >= 12 * 3600
    assert set(lunch["day_of_week"].to_list()) == {3}


def test_a_bag_of_an_imported_site_graph(tmp_path: Path) -> None:
    graph = SHARED_DATA / "nav2" / "turtlebot3_graph.geojson"
    if not graph.exists():
        pytest.skip(f"{graph} not available")
    site = import_site(
        graph, SHARED_DATA / "nav2" / "tb3_sandbox.yaml", name="tb3", timezone="Asia/Tokyo"
    )
    world_file = tmp_path / "tb3.yaml"
    world_file.write_text(site.text)
    stops = site.world.tasks.stops
    run = _short_run(
        str(world_file), (stops[0], stops[1], stops[0]), "tb3-0", datetime(2024, 7, 1, 8, 0)
    )
    dp = _processed(tmp_path, [run])
    steps = tables.read_partition("steps", dp.steps, "tb3-0")
    row = tables.read_partition("traces", dp.traces, "tb3-0").row(0, named=True)
    assert row["world"] == "tb3" and row["has_truth"]
    # stamped in UTC, local features in Tokyo (UTC + 9): the run starts at 08:00 local
    assert 8 * 3600 <= steps["time_of_day_s"][0] < 8 * 3600 + 60
    assert steps["t_ns"][0] // S % 86400 == 23 * 3600 + steps["time_of_day_s"][0] % 3600
    events = tables.read_partition("events", dp.events, "tb3-0")
    assert events.height > 0 and set(events["arc"].to_list()) <= set(site.world.arcs)
    # (recovery is not scored here: on this 4 x 4 m sandbox every arc is one cell long)


def test_the_simulator_s_cdr_is_the_library_s(tmp_path: Path) -> None:
    # the fast fixed-layout encoder against rosbags: every message of a simulated depot run
    # decodes with the library and re-encodes to the same bytes, with the values it was given
    run = _short_run("depot", ("0", "24"), "depot-0", datetime(2024, 3, 31, 10, 0))
    msgs, _ = bag_messages(simulate_run(run))
    seen: set[str] = set()
    for _, _, topic, typ, data in msgs:
        msg = REFERENCE.deserialize_cdr(data, typ)
        assert bytes(REFERENCE.serialize_cdr(msg, typ)) == data, topic
        seen.add(typ)
    assert len(seen) == 7
    cloud: Any = next(
        REFERENCE.deserialize_cdr(d, typ) for _, _, _, typ, d in msgs if "Cloud" in typ
    )
    assert len(cloud.particles) == PARTICLES and cloud.header.frame_id == "map"
    assert abs(sum(p.weight for p in cloud.particles) - 1.0) < 1e-9
    q = cloud.particles[0].pose.orientation
    assert abs(q.z**2 + q.w**2 - 1.0) < 1e-12 and q.x == q.y == 0.0


def test_action_goals_of_a_simulated_run_are_its_legs(tmp_path: Path) -> None:
    # the same depot run sent as the recipe's action goals (NavigateToPose + nav2_route by node
    # id), as route goals alone (read through the graph's node ids) and on /goal_pose alone:
    # every step gets the simulator's own leg and goal
    stops = ("0", "24", "9", "2")
    base = _short_run("depot", stops, "depot-a", datetime(2024, 4, 1, 8, 0))
    runs = [
        replace(base, bag_goals=("navigate_to_pose", "route_goal")),
        replace(base, trace="depot-r", bag_goals=("route_goal",)),
        replace(base, trace="depot-p", bag_goals=("goal_pose",)),
    ]
    dp = _processed(tmp_path, runs)
    sim = simulate_run(base)
    t_sim = np.array([s.t_ns for s in sim.steps])
    leg_sim = np.array([s.leg.index for s in sim.steps])
    topics = {r.trace: set(read_bag(dp.raw / r.trace, load_config()).topics) for r in runs}
    assert NAVIGATE_TOPIC in topics["depot-a"] and "/goal_pose" not in topics["depot-a"]
    assert topics["depot-r"] & {NAVIGATE_TOPIC, "/goal_pose"} == set()
    legs = {}
    for r in runs:
        steps = tables.read_partition("steps", dp.steps, r.trace)
        t = steps["t_ns"].to_numpy()
        truth = leg_sim[np.searchsorted(t_sim, t, side="right") - 1]
        legs[r.trace] = steps["leg"].to_numpy()
        goals = np.array(steps["goal"].to_list())
        want = np.array([stops[1 + int(k)] for k in truth])
        # the route goal is the navigator's, 1 ms after the leg starts: a step may fall between
        share = 0.99 if r.trace == "depot-r" else 1.0
        assert (legs[r.trace] == truth).mean() >= share and (goals == want).mean() >= share
        got = dict(zip(steps["leg"].to_list(), steps["goal"].to_list(), strict=True))
        assert got == {k: stops[1 + k] for k in range(len(stops) - 1)}, r.trace
    assert (legs["depot-a"] == legs["depot-p"]).all()  # same instants as /goal_pose
