"""The independent writer: its bags read back, its cloud follows AMCL's update rule, its truth
is where the robot was, its graphs have the shapes they claim, and the pipeline ingests it."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections import Counter
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tests.independent import amcl, graphs, robot, schedule
from tests.independent.messages import FEEDBACK_TOPIC, ROUTE_TOPIC
from tests.independent.write import TRUTH_DIR, Job, write_dataset

TUESDAY_AFTERNOON = (
    int(datetime(2026, 10, 27, 14, 20, tzinfo=ZoneInfo("America/New_York")).timestamp()) * 10**9
)
NEEDS_NAV2 = pytest.mark.skipif(
    not graphs.SHARED_NAV2.is_dir(), reason=f"{graphs.SHARED_NAV2} not available"
)


def _job(tmp: Path, graph: Path, runs: int, route: bool = False, seed: int = 3) -> Job:
    return Job(str(graph), str(tmp), seed, runs, 7, None, route, 0.5)


@pytest.fixture(scope="module")
def depot_bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("indie")
    if not graphs.SHARED_NAV2.is_dir():
        pytest.skip(f"{graphs.SHARED_NAV2} not available")
    write_dataset(_job(out, graphs.public("depot_graph"), 3, route=True), progress=False)
    return out


def _read(bag: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag]) as r:
        for con, t, raw in r.messages():
            out.setdefault(con.topic, []).append((t, r.deserialize(raw, con.msgtype)))
    return out


@NEEDS_NAV2
def test_every_message_of_every_bag_deserializes(depot_bags: Path) -> None:
    bags = sorted((depot_bags / "raw").iterdir())
    assert len(bags) == 3
    for bag in bags:
        assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap"))
        msgs = _read(bag)
        counts = Counter({k: len(v) for k, v in msgs.items()})
        assert set(counts) == {
            "/odom",
            "/tf",
            "/cmd_vel",
            "/particle_cloud",
            "/amcl_pose",
            "/goal_pose",
            FEEDBACK_TOPIC,
            ROUTE_TOPIC,
        }
        assert counts["/odom"] == counts["/cmd_vel"] and counts["/odom"] > 200
        # 20 Hz odometry, stamps = log times, UTC of the default start (October 2026)
        stamps = np.array([t for t, _ in msgs["/odom"]])
        assert np.allclose(np.diff(stamps), 50_000_000)
        head = msgs["/odom"][0][1].header  # type: ignore[attr-defined]
        assert head.stamp.sec * 10**9 + head.stamp.nanosec == stamps[0]
        assert 1_790_000_000 < head.stamp.sec < 1_800_000_000
        for _, c in msgs["/particle_cloud"]:
            assert len(c.particles) == 100  # type: ignore[attr-defined]
            assert abs(sum(p.weight for p in c.particles) - 1.0) < 1e-9  # type: ignore[attr-defined]
        fb = msgs[FEEDBACK_TOPIC][1][1].feedback  # type: ignore[attr-defined]
        assert fb.current_edge_id in graphs.load(depot_bags / "graph.geojson").edges


@NEEDS_NAV2
def test_same_arguments_give_the_same_bytes(depot_bags: Path, tmp_path: Path) -> None:
    write_dataset(_job(tmp_path, graphs.public("depot_graph"), 3, route=True), progress=False)

    def digest(root: Path) -> list[str]:
        files = sorted((root / "raw").rglob("*.mcap")) + sorted((root / TRUTH_DIR).glob("*"))
        return [hashlib.sha256(f.read_bytes()).hexdigest() for f in files]

    assert digest(tmp_path) == digest(depot_bags)


def _yaw(q: object) -> float:
    return 2 * math.atan2(q.z, q.w)  # type: ignore[attr-defined]


@NEEDS_NAV2
def test_the_cloud_updates_on_amcl_rule_and_never_while_stopped(depot_bags: Path) -> None:
    loc = amcl.Localiser()
    for bag in sorted((depot_bags / "raw").iterdir()):
        msgs = _read(bag)
        t = np.array([s for s, _ in msgs["/odom"]])
        pose = [m.pose.pose for _, m in msgs["/odom"]]  # type: ignore[attr-defined]
        x = np.array([p.position.x for p in pose])
        y = np.array([p.position.y for p in pose])
        yaw = np.array([_yaw(p.orientation) for p in pose])
        cloud_t = [s for s, _ in msgs["/particle_cloud"]]
        assert cloud_t == [s for s, _ in msgs["/amcl_pose"]]
        idx = np.searchsorted(t, cloud_t)
        assert np.array_equal(t[idx], cloud_t) and idx[0] == 0
        for a, b in itertools.pairwise(idx.tolist()):
            moved = np.hypot(x[a + 1 : b + 1] - x[a], y[a + 1 : b + 1] - y[a])
            turned = np.abs((yaw[a + 1 : b + 1] - yaw[a] + np.pi) % (2 * np.pi) - np.pi)
            due = (moved >= loc.update_m - 1e-9) | (turned >= loc.update_rad - 1e-9)
            # the first odometry sample past either threshold, and none before it
            assert due[-1] and not due[:-1].any()
            # the robot moved in the odometry sample before the update: no cloud while stopped
            assert x[b] != x[b - 1] or y[b] != y[b - 1] or yaw[b] != yaw[b - 1]


def test_truth_starts_after_the_turn_and_ends_at_the_node(tmp_path: Path) -> None:
    g = graphs.from_features("warehouse", graphs.warehouse()["features"])
    sched = schedule.build(schedule.DEFAULT_RECIPE, g)
    bot = robot.Robot()
    slowed = 0
    for i in range(12):
        rng = np.random.default_rng([5, i])
        # every run inside a rule of the default schedule half the time (a Tuesday afternoon)
        start = sched.run_starts(1, 1, rng)[0] if i % 2 else TUESDAY_AFTERNOON
        run = robot.drive(g, bot, sched, rng, start, 3)
        s = robot.sample(run, 1000.0)  # 1 ms: the truth's instants to the millisecond
        for tr in run.traversals:
            e = g.edges[tr["edge"]]
            at = np.searchsorted(s.t, [tr["entry_ns"], tr["exit_ns"]])
            (sx, sy), (ex, ey) = g.nodes[e.start], g.nodes[e.end]
            assert math.hypot(s.x[at[0]] - sx, s.y[at[0]] - sy) < 1e-3
            assert math.hypot(s.x[at[1]] - ex, s.y[at[1]] - ey) < 1e-3
            assert abs((s.yaw[at[0]] - e.heading + np.pi) % (2 * np.pi) - np.pi) < 1e-6
            # a millisecond before the entry the robot is still at the node (turning or stopped)
            assert math.hypot(s.x[at[0] - 1] - sx, s.y[at[0] - 1] - sy) < 1e-3
            # after leaving the node it never stops on an edge unless the edge is slowed
            inside = slice(at[0], at[1])
            assert (s.v[inside] == 0).any() == (tr["slowdown"] > 1)
            weight = (tr["exit_ns"] - tr["entry_ns"]) / 1e9 * bot.speed_m_s / e.length_m
            assert tr["weight"] == pytest.approx(weight)
            assert tr["weight"] == pytest.approx(tr["slowdown"], abs=1e-6)
            slowed += tr["slowdown"] > 1
    assert slowed > 0


def _segments_cross(
    p: tuple[float, float], q: tuple[float, float], r: tuple[float, float], s: tuple[float, float]
) -> bool:
    def side(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    return side(p, q, r) * side(p, q, s) < 0 and side(r, s, p) * side(r, s, q) < 0


def _passes_through(g: graphs.Graph, e: graphs.Edge) -> bool:
    (ax, ay), (bx, by) = g.nodes[e.start], g.nodes[e.end]
    for n, (x, y) in g.nodes.items():
        if n in (e.start, e.end):
            continue
        u = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / e.length_m**2
        if 0 < u < 1 and abs((x - ax) * (by - ay) - (y - ay) * (bx - ax)) / e.length_m < 1e-6:
            return True
    return False


def test_hand_made_graphs_have_their_shapes() -> None:
    g = {k: graphs.from_features(k, make()["features"]) for k, make in graphs.HAND_MADE.items()}
    assert any(_passes_through(g["collinear_skip"], e) for e in g["collinear_skip"].edges.values())
    assert min(e.length_m for e in g["close_nodes"].edges.values()) < 1.0
    out0 = [e.heading for e in g["small_angles"].edges.values() if e.start == 0]
    assert min(abs(a - b) for a in out0 for b in out0 if a != b) < math.radians(15)
    c = g["crossing"]
    assert any(
        _segments_cross(c.nodes[a.start], c.nodes[a.end], c.nodes[b.start], c.nodes[b.end])
        for a in c.edges.values()
        for b in c.edges.values()
    )
    lengths = [e.length_m for e in g["long_short"].edges.values()]
    assert max(lengths) >= 20 and min(lengths) <= 0.6 + 1e-9
    ow = g["one_way"]
    assert any(ow.reverse_of(e) is None for e in ow.edges.values())
    wh = g["warehouse"]
    assert 60 <= len(wh.nodes) <= 100
    assert sum(_passes_through(wh, e) for e in wh.edges.values()) >= 4
    xs = sorted({round(x, 6) for x, _ in wh.nodes.values() if x >= 0})
    assert np.allclose(np.diff(xs), 2.0)


@pytest.mark.parametrize("name", [*graphs.HAND_MADE, *graphs.PUBLIC_GRAPHS])
def test_the_writer_drives_every_graph(name: str, tmp_path: Path) -> None:
    path = graphs.resolve(name, tmp_path / "graphs")
    if not path.exists():
        pytest.skip(f"{path} not available")
    truths = write_dataset(_job(tmp_path / "out", path, 1), progress=False)
    g = graphs.load(path)
    trs = truths[0]["traversals"]
    assert trs and all(tr["edge"] in g.edges for tr in trs)
    # consecutive traversals chain node to node and never overlap in time
    for a, b in itertools.pairwise(trs):
        assert b["entry_ns"] >= a["exit_ns"]
    saved = json.loads((tmp_path / "out" / TRUTH_DIR / "run-0000.json").read_text())
    assert saved["traversals"] == trs


@NEEDS_NAV2
def test_the_pipeline_ingests_the_bags_without_a_reject(depot_bags: Path, tmp_path: Path) -> None:
    from pipeline.core.paths import DataPaths
    from pipeline.model.site import import_site
    from pipeline.wiring.run import Settings, process_traces, raw_files

    site = import_site(depot_bags / "graph.geojson", name="depot", timezone="America/New_York")
    world = tmp_path / "depot.yaml"
    world.write_text(site.text)
    dp = DataPaths(tmp_path / "data")
    dp.root.mkdir(parents=True)
    (dp.root / "rosbag.yaml").write_text(f"world: {world}\n")
    ran = process_traces(dp, raw_files(depot_bags / "raw"), Settings(), jobs=1, progress=False)
    assert ran and {m.status for m in ran} == {"ok"}, [m.reason for m in ran]
