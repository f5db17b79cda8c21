"""The simulated robot: traces that validate, honest beliefs, reached goals, slow lunch hours."""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import replace
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import jsonschema
import networkx as nx
import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from pipeline.core import paths
from pipeline.formats.foxglove import COST_RGBA, WELL_KNOWN, read_viz
from pipeline.formats.trace import TOPICS, read_trace
from pipeline.model.costs import CostLookup
from pipeline.model.datasets import RunSpec, parse_recipe, runs
from pipeline.model.planner import Planner
from pipeline.model.pomdp import FORWARD, compile_world
from pipeline.model.world import World, load_world
from pipeline.stages.simulate import (
    Environment,
    RouteError,
    default_route,
    desired_headings,
    kinematics,
    run_model,
    sampled_obs,
    sampled_state,
    simulate_trace,
)
from pipeline.wiring.shells import train_stage
from tests import lobby_events

RECIPE = """
name: t
world: wean-lobby
n_traces: 8
seed: 11
start_date: 2024-03-04
days: 7
time_of_day: [{from: "07:00", to: "19:00"}]
"""
MONDAY = datetime(2024, 3, 4)
LOBBY_SEED = 2  # stops O4 -> O1 -> O4: both legs cross the lobby on the shortest route


@pytest.fixture(scope="module")
def traces(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("raw")
    return [simulate_trace(r, out) for r in runs(parse_recipe(RECIPE))]


def _messages(path: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Every message by topic via the plain mcap reader: (log_time, decoded JSON)."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in TOPICS | WELL_KNOWN}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, orjson.loads(message.data)))
    return out


def _lobby_seconds(path: Path, world: World) -> float:
    """Seconds of the steps that started on a lobby cell (the truth channel's departure cell)."""
    model = compile_world(world)
    lobby = {
        c
        for c in range(model.n_cells)
        if (model.cell_arc[c] >= 0 and world.arcs[int(model.cell_arc[c])].type == "lobby")
        or (
            model.cell_node[c] >= 0
            and world.nodes[model.node_ids[int(model.cell_node[c])]].kind == "lobby"
        )
    }
    tc = read_trace(path)
    truth, times = tc.messages["/truth/pose"], tc.log_times["/truth/pose"]
    return sum(
        (times[k] - times[k - 1]) / 1e9
        for k in range(1, len(truth))
        if truth[k - 1]["cell"] in lobby
    )


def test_every_message_validates_against_its_schema(traces: list[Path]) -> None:
    validators = {
        t: jsonschema.Draft202012Validator(
            orjson.loads((paths.SCHEMAS / "mcap" / f"{s}.json").read_bytes())
        )
        for t, s in (TOPICS | WELL_KNOWN).items()
    }
    for path in traces:
        msgs = _messages(path)
        n = len(msgs["/nav/belief"])
        assert n > 20
        for topic, items in msgs.items():
            if topic in TOPICS:
                assert [m["step"] for _, m in items] == list(range(n)), (path, topic)
            for _, m in items:
                validators[topic].validate(m)
        times = [t for t, _ in msgs["/nav/belief"]]
        assert all(b > a for a, b in itertools.pairwise(times))
        for topic in (*TOPICS, "/viz/belief", "/viz/truth_pose"):
            assert [t for t, _ in msgs[topic]] == times
        # the believed frame at step 0 and whenever the belief's most likely state moves
        tf = [t for t, _ in msgs["/viz/tf"]]
        assert tf[0] == times[0] and set(tf) <= set(times) and len(tf) > n // 2
        # the map once, at step 0; every well-known message stamped with its log time
        assert [t for t, _ in msgs["/viz/map"]] == times[:1]
        for t, m in msgs["/viz/truth_pose"] + msgs["/viz/belief"]:
            assert m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] == t
        for (_, truth), (_, pose) in zip(msgs["/truth/pose"], msgs["/viz/truth_pose"], strict=True):
            assert pose["pose"]["position"] == {"x": truth["x"], "y": truth["y"], "z": 0.0}


def test_read_trace_round_trip(traces: list[Path]) -> None:
    world = load_world("wean-lobby")
    for path, run in zip(traces, runs(parse_recipe(RECIPE)), strict=True):
        tc = read_trace(path)
        assert tc.partial is None
        assert (tc.meta.trace, tc.meta.kind, tc.meta.world) == (path.stem, "robot", "wean-lobby")
        assert (tc.meta.world_hash, tc.meta.seed) == (world.hash, run.seed)
        assert tc.meta.model_hash == compile_world(world).hash
        assert tc.meta.start_ns == tc.log_times["/nav/belief"][0]
        assert tc.meta.noise == {
            "sensor_false": 0.05,
            "advance": [0.1, 0.8, 0.1],
            "turn_fail": 0.05,
        }
        assert tc.world_text == world.source
        extra = tc.meta.extra
        assert extra["recipe"] == "t" and extra["planner"] == "default_route"
        assert int(extra["n_steps"]) == len(tc.messages["/nav/belief"])
        assert len(extra["stops"].split(",")) == int(extra["n_legs"]) + 1


def test_step_zero_and_step_semantics(traces: list[Path]) -> None:
    model = compile_world(load_world("wean-lobby"))
    for path in traces:
        tc = read_trace(path)
        m = tc.messages
        start = tc.meta.extra["stops"].split(",")[0]
        assert m["/nav/action"][0]["action"] == "stop"
        assert {s // 4 for s in m["/nav/belief"][0]["states"]} == {model.node_cell[start]}
        assert m["/truth/pose"][0]["cell"] == model.node_cell[start]
        dt = np.diff(tc.log_times["/nav/belief"]) / 1e9
        speed = float(tc.meta.extra["commanded_speed_cm_s"])
        for k, (act, sit) in enumerate(zip(m["/nav/action"], m["/nav/situation"], strict=True)):
            assert sit["commanded_speed_cm_s"] == speed
            if k == 0:
                continue
            a, d = act["action"], dt[k - 1]
            if a == "stop":
                assert d == pytest.approx(1.0)
            elif a == "forward":
                assert sit["measured_speed_cm_s"] == pytest.approx(100 / d, rel=1e-3)
                slow = m["/truth/pose"][k]["slowdown"]
                assert 0.5 < d * speed / 100 / slow < 2.0  # lognormal jitter, sigma 0.1
            else:
                assert sit["measured_speed_cm_s"] == 0 and 1.5 < d < 6.0
            # the true state moved as the model allows
            s0, s1 = m["/truth/pose"][k - 1]["state"], m["/truth/pose"][k]["state"]
            code = ("forward", "turn_left", "turn_right", "stop").index(a)
            assert model.trans[code][s0, s1] > 0


def test_beliefs_are_sparse_distributions(traces: list[Path]) -> None:
    for path in traces:
        for b in read_trace(path).messages["/nav/belief"]:
            assert b["states"] == sorted(set(b["states"]))
            assert sum(b["probs"]) == pytest.approx(1.0, abs=1e-4)
            assert min(b["probs"]) >= 1e-4 - 1e-6


def test_the_belief_tracks_the_truth(traces: list[Path]) -> None:
    """Measured on these 8 traces: the true state has belief >= 0.3 on 68% of steps (dead
    reckoning spreads the belief along featureless corridors), it is never dropped from the
    logged belief, and >= 0.5 of the mass is within one cell of the truth (same heading) on 89%."""
    model = compile_world(load_world("wean-lobby"))
    exact, near, logged = [], [], []
    for path in traces:
        m = read_trace(path).messages
        for b, t in zip(m["/nav/belief"], m["/truth/pose"], strict=True):
            p = dict(zip(b["states"], b["probs"], strict=True))
            exact.append(p.get(t["state"], 0.0))
            logged.append(t["state"] in p)
            s = np.array(b["states"])
            close = (np.abs(model.cell_xy[s // 4] - [t["x"], t["y"]]).sum(axis=1) <= 1) & (
                s % 4 == t["heading"]
            )
            near.append(float(np.array(b["probs"])[close].sum()))
    assert np.mean(np.array(exact) >= 0.3) >= 0.6
    assert np.mean(np.array(near) >= 0.5) >= 0.75
    assert np.mean(logged) >= 0.99


def test_goals_are_reached_with_detours(traces: list[Path]) -> None:
    reached, backtracks = 0, 0
    for path in traces:
        tc = read_trace(path)
        reached += tc.meta.extra["outcome"] == "all legs reached"
        legs: dict[int, bool] = {}
        for leg in {s["leg"] for s in tc.messages["/nav/situation"]}:
            cells = [
                t["cell"]
                for t, s in zip(
                    tc.messages["/truth/pose"], tc.messages["/nav/situation"], strict=True
                )
                if s["leg"] == leg
            ]
            moves = [c for i, c in enumerate(cells) if i == 0 or c != cells[i - 1]]
            legs[leg] = any(moves[i] == moves[i + 2] for i in range(len(moves) - 2))
        backtracks += any(legs.values())
        # the robot believes it is at each reached goal when it stops there
        for k, (a, s) in enumerate(
            zip(tc.messages["/nav/action"], tc.messages["/nav/situation"], strict=True)
        ):
            nxt = (
                tc.messages["/nav/situation"][k + 1]
                if k + 1 < len(tc.messages["/nav/situation"])
                else None
            )
            if k > 0 and nxt is not None and nxt["leg"] != s["leg"]:
                assert a["action"] == "stop" and nxt["leg"] == s["leg"] + 1
    assert reached >= 7  # measured: 8 of 8 (199 of 200 in the default dataset)
    assert backtracks >= 1  # a missed turn or a junction overshoot, then a U-turn


def test_prior_arc_follows_the_route(traces: list[Path]) -> None:
    for path in traces:
        sits = read_trace(path).messages["/nav/situation"]
        assert sits[0]["prior_arc"] == -1
        for a, b in itertools.pairwise(sits):
            if b["prior_arc"] != a["prior_arc"]:
                assert b["prior_arc"] in b["route"]
        last = sits[-1]
        assert last["prior_arc"] == last["route"][-1]


def test_same_spec_same_bytes(tmp_path: Path) -> None:
    run = runs(parse_recipe(RECIPE))[3]
    a = simulate_trace(run, tmp_path / "a")
    b = simulate_trace(run, tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    assert [p.name for p in (tmp_path / "a").iterdir()] == [f"{run.trace}.mcap"]


def test_lunch_crowd_slows_the_lobby(tmp_path: Path) -> None:
    world = load_world("wean-lobby")
    lunch = simulate_trace(
        RunSpec("lunch", "t", "wean-lobby", LOBBY_SEED, MONDAY.replace(hour=12)), tmp_path
    )
    morning = simulate_trace(
        RunSpec("morning", "t", "wean-lobby", LOBBY_SEED, MONDAY.replace(hour=9)), tmp_path
    )
    a, b = read_trace(lunch).messages, read_trace(morning).messages
    # the schedule changes times only: the same draws give the same path
    assert [t["state"] for t in a["/truth/pose"]] == [t["state"] for t in b["/truth/pose"]]
    slow_l, slow_m = _lobby_seconds(lunch, world), _lobby_seconds(morning, world)
    assert slow_m > 20  # the route crosses the lobby
    assert slow_l > 2.5 * slow_m  # slowdown 4 on forward steps, turns unchanged
    assert max(t["slowdown"] for t in a["/truth/pose"]) == pytest.approx(4.0)


def test_slowdown_rules() -> None:
    world = load_world("wean-lobby")
    model = compile_world(world)
    env = Environment(world, model, {12: 2.0, 1: 1.5})
    lunch, night = env.cell_slowdowns(MONDAY.replace(hour=12)), env.cell_slowdowns(MONDAY)
    inner12 = np.flatnonzero(model.cell_arc == 12)
    inner1 = np.flatnonzero(model.cell_arc == 1)
    assert set(lunch[inner12]) == {8.0}  # product of the lunch crowd and the obstacle
    assert set(night[inner12]) == {2.0} and set(night[inner1]) == {1.5}
    # a junction is slow only when all its arcs are: L46_0 is all lobby, L40_0 meets corridor A
    assert lunch[model.node_cell["L46_0"]] == 4.0
    assert lunch[model.node_cell["L40_0"]] == 1.0
    assert lunch[model.node_cell["A0"]] == 1.5  # its only arc has the obstacle
    assert env.cell_slowdowns(datetime(2024, 3, 9, 12)).max() == 2.0  # Saturday: no crowd


def test_a_custom_planner_is_used_for_every_leg(tmp_path: Path) -> None:
    calls: list[tuple[str, str, datetime]] = []

    def avoid_lobby(world: World, start: str, goal: str, when: datetime) -> list[int]:
        calls.append((start, goal, when))
        g = nx.Graph()
        for a in world.arcs.values():
            if a.type != "lobby":
                g.add_edge(a.u, a.v, weight=a.length, arc=a.id)
        nodes = nx.shortest_path(g, start, goal, weight="weight")
        return [g.edges[u, v]["arc"] for u, v in itertools.pairwise(nodes)]

    path = simulate_trace(
        RunSpec("bypass", "t", "wean-lobby", LOBBY_SEED, MONDAY.replace(hour=12)),
        tmp_path,
        plan_route=avoid_lobby,
    )
    tc = read_trace(path)
    stops = tc.meta.extra["stops"].split(",")
    assert [(s, g) for s, g, _ in calls] == list(itertools.pairwise(stops))
    assert calls[0][2] == MONDAY.replace(hour=12) and calls[1][2] > calls[0][2]
    routes = {tuple(s["route"]) for s in tc.messages["/nav/situation"]}
    assert all(50 in r for r in routes) and not any(12 in r or 13 in r for r in routes)
    assert "avoid_lobby" in tc.meta.extra["planner"]


def test_a_broken_route_is_refused(tmp_path: Path) -> None:
    def broken(world: World, start: str, goal: str, when: datetime) -> list[int]:
        return default_route(world, start, goal, when)[:-1]

    run = RunSpec("broken", "t", "wean-lobby", LOBBY_SEED, MONDAY)
    with pytest.raises(RouteError, match="not at goal"):
        simulate_trace(run, tmp_path, plan_route=broken)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_noise_scale_changes_the_recorded_model(tmp_path: Path) -> None:
    run = RunSpec("noisy", "t", "wean-lobby", 5, MONDAY.replace(hour=9), noise_scale=2.0)
    meta = read_trace(simulate_trace(run, tmp_path)).meta
    world = load_world("wean-lobby")
    assert meta.model_hash == run_model(run).hash != compile_world(world).hash
    assert meta.noise["sensor_false"] == pytest.approx(0.1)
    assert meta.noise["advance"] == pytest.approx([0.2, 0.6, 0.2])


def test_sampling_follows_the_model() -> None:
    model = compile_world(load_world("wean-lobby"))
    kin = kinematics(model)
    rng = np.random.Generator(np.random.PCG64(0))
    s = 4 * model.node_cell["A2"]  # facing east at a door junction
    n = 20000
    obs = (
        np.bincount(
            [sampled_obs(int(model.true_obs[s]), 0.05, rng.random(3)) for _ in range(n)],
            minlength=27,
        )
        / n
    )
    assert np.abs(obs - model.obs_lik[s]).max() < 0.01
    moves = Counter(sampled_state(kin, model, FORWARD, s, float(rng.random())) for _ in range(n))
    row = model.trans[FORWARD][s]
    for s2, p in zip(row.indices, row.data, strict=True):
        assert moves[int(s2)] / n == pytest.approx(p, abs=0.01)


def test_desired_headings_follow_the_route_and_lead_back() -> None:
    world = load_world("wean-lobby")
    model = compile_world(world)
    route = default_route(world, "O1", "O4", MONDAY)
    assert 12 in route and 50 not in route
    goal = model.node_cell["O4"]
    want = desired_headings(model, route, goal)
    assert want[goal] == -1
    a1, a4 = model.node_cell["A1"], model.node_cell["A4"]
    assert want[a1] == 0 and want[a4] == 0  # east along corridor A
    assert want[model.node_cell["O1"]] == 3  # out of the office, south
    # off the route in the bypass, just past A4: back to A4 (north), not on round the bypass
    p_cells = np.flatnonzero(model.cell_arc == 50)
    nearest = p_cells[np.argmin(np.abs(model.cell_xy[p_cells, 1]))]
    assert want[nearest] == 1


def test_a_learned_planner_colours_the_map_by_cost_class(tmp_path: Path) -> None:
    # the loop's runs are planned with the lookup: their /viz/map shows its weights at the start
    dp = lobby_events.write_dataset(tmp_path / "lobby")
    train_stage(dp)
    world = load_world("wean-lobby")
    planner = Planner(world, CostLookup.load(dp.costs))
    run = RunSpec("learned", "t", "wean-lobby", LOBBY_SEED, MONDAY.replace(hour=12, minute=15))
    path = simulate_trace(run, tmp_path / "raw", plan_route=planner.plan_route)
    scene = next(v.msg for v in read_viz(path, ["/viz/map"]))
    arcs = {e["id"]: e for e in scene["entities"]}
    meta = {kv["key"]: kv["value"] for kv in arcs["arc-12"]["metadata"]}
    assert float(meta["weight"]) > 2.5
    assert arcs["arc-12"]["lines"][0]["color"]["r"] == COST_RGBA[3][0]
    plain = simulate_trace(replace(run, trace="plain"), tmp_path / "raw")
    scene = next(v.msg for v in read_viz(plain, ["/viz/map"]))
    assert all("weight" not in {kv["key"] for kv in e["metadata"]} for e in scene["entities"])


def test_routes_keep_one_way_arcs_one_way() -> None:
    from datetime import datetime

    from pipeline.stages.simulate import ExploringRoutes, default_route
    from tests.model.test_site import one_way_site

    world = one_way_site()
    when = datetime(2024, 3, 4, 12, 0)
    assert default_route(world, "1", "2", when) == [7]
    assert default_route(world, "2", "1", when) == [8, 10]
    for seed in range(5):
        assert 7 not in ExploringRoutes(1.0, seed)(world, "2", "1", when)


def test_depot_runs_validate_and_forward_steps_take_their_link_length(tmp_path: Path) -> None:
    validators = {
        t: jsonschema.Draft202012Validator(
            orjson.loads((paths.SCHEMAS / "mcap" / f"{s}.json").read_bytes())
        )
        for t, s in (TOPICS | WELL_KNOWN).items()  # the Foxglove channels too
    }
    model = compile_world(load_world("depot"))
    ratios, headings = [], set()
    for seed in range(3):
        run = RunSpec(f"depot-{seed}", "t", "depot", seed, MONDAY + timedelta(hours=15))
        msgs = _messages(simulate_trace(run, tmp_path))
        for topic, items in msgs.items():
            for _, m in items:
                validators[topic].validate(m)
        for (_, sit), (_, act), (_, pose) in zip(
            msgs["/nav/situation"], msgs["/nav/action"], msgs["/truth/pose"], strict=True
        ):
            c = pose["cell"]
            assert [pose["x"], pose["y"]] == model.cell_xy[c].tolist()
            assert pose["state"] == model.state(c, pose["heading"])
            headings.add(pose["heading"])
            if act["action"] == "forward" and pose["slowdown"] == 1.0:
                ratios.append(sit["measured_speed_cm_s"] / sit["commanded_speed_cm_s"])
        # Foxglove's true pose faces the state's heading at its real angle (not a quarter turn)
        for (_, pose), (_, fox) in zip(msgs["/truth/pose"], msgs["/viz/truth_pose"], strict=True):
            x, y, yaw = model.state_pose(pose["state"])
            q = fox["pose"]["orientation"]
            assert (fox["pose"]["position"]["x"], fox["pose"]["position"]["y"]) == (x, y)
            assert abs(math.remainder(2 * math.atan2(q["z"], q["w"]) - yaw, 2 * math.pi)) < 1e-5
    # measured = link length / duration: the commanded speed up to the lognormal jitter
    assert 0.95 < float(np.median(ratios)) < 1.05 and len(ratios) > 50
    assert max(headings) >= 4  # a junction of five arcs has more than four headings
