"""The ROS 2 bag reader: real bags written by the rosbags library; bad bags named and explained."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline.core.errors import TraceError
from pipeline.formats.rosbag import (
    MSGDEF_SEP,
    BagConfig,
    bag_typestore,
    is_bag,
    load_config,
    parse_config,
    particle_array,
    read_bag,
)
from pipeline.wiring.run import raw_files
from tests.conftest import shared_mcaps
from tests.nav2_bags import (
    NAVIGATE_TOPIC,
    ROUTE_TOPIC,
    T0,
    TS,
    Bag,
    S,
    cloud,
    goal_event,
    straight_run,
)


def test_particle_array_matches_the_library_decoding() -> None:
    rng = np.random.default_rng(3)
    n = 300
    xs, ys = rng.normal(5, 2, n).tolist(), rng.normal(-1, 2, n).tolist()
    yaws, ws = rng.uniform(-3, 3, n).tolist(), rng.dirichlet(np.ones(n)).tolist()
    data = bytes(
        TS.serialize_cdr(cloud(T0 + 123, xs, ys, yaws, ws, "map_x"), "nav2_msgs/msg/ParticleCloud")
    )
    stamp, frame, arr = particle_array(data)
    lib: Any = TS.deserialize_cdr(data, "nav2_msgs/msg/ParticleCloud")
    assert stamp == T0 + 123 and frame == lib.header.frame_id == "map_x"
    want = np.array(
        [
            (p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
             p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w, p.weight)
            for p in lib.particles
        ]
    )  # fmt: skip
    assert arr.shape == (n, 8) and np.array_equal(arr, want)
    # an empty cloud is a (0, 8) array too
    empty = bytes(TS.serialize_cdr(cloud(T0, [], [], [], []), "nav2_msgs/msg/ParticleCloud"))
    assert particle_array(empty)[2].shape == (0, 8)


def test_a_rosbag2_folder_and_a_bare_mcap_read_the_same(tmp_path: Path) -> None:
    bag = straight_run()
    folder = bag.write_rosbag2(tmp_path / "run-folder")
    bare = bag.write_mcap(tmp_path / "run-bare.mcap")
    assert is_bag(folder) and is_bag(bare)
    assert [Path(p) for p in raw_files(tmp_path)] == [bare, folder]
    a, b = (read_bag(p, load_config()) for p in (folder, bare))
    assert a.clouds is not None and b.clouds is not None
    assert a.messages == b.messages == len(bag.msgs)
    assert np.array_equal(a.clouds.x, b.clouds.x) and np.array_equal(a.clouds.stamp, b.clouds.stamp)
    assert a.odom is not None and b.odom is not None
    assert np.allclose(a.odom.cols["vx"], b.odom.cols["vx"])
    assert a.custom == {"sitcost.world": "wean-lobby"}  # rosbag2 custom data
    assert a.topics["/particle_cloud"] == "nav2_msgs/msg/ParticleCloud"


def test_types_come_from_the_bags_own_schemas() -> None:
    text, _ = TS.generate_msgdef("nav2_msgs/msg/ParticleCloud", ros_version=2)
    ts = bag_typestore({"nav2_msgs/msg/ParticleCloud": text}, "bag")
    assert "nav2_msgs/msg/Particle" in ts.fielddefs  # nested definitions parsed from the record
    with pytest.raises(TraceError, match="cannot be parsed"):
        bag_typestore({"x/msg/Y": "float64 x\n!! not a field"}, "bag")


def test_a_changed_message_layout_falls_back_to_the_library(tmp_path: Path) -> None:
    # a ParticleCloud whose definition differs from Jazzy's (an extra field): not read by the
    # structured-array path, but by the library from the bag's own schema
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(
        get_types_from_msg("geometry_msgs/Pose pose\nfloat64 weight\n", "nav2_msgs/msg/Particle")
    )
    ts.register(
        get_types_from_msg(
            "std_msgs/Header header\nuint32 generation\nnav2_msgs/Particle[] particles\n",
            "nav2_msgs/msg/ParticleCloud",
        )
    )
    bag = straight_run()
    T = ts.types
    odd = bag.msgs[:]
    bag.msgs = []
    for t, topic, msg in odd:
        if topic == "/particle_cloud":
            msg = T["nav2_msgs/msg/ParticleCloud"](
                header=msg.header,
                generation=7,
                particles=[
                    T["nav2_msgs/msg/Particle"](pose=p.pose, weight=p.weight) for p in msg.particles
                ],
            )
        bag.add(t, topic, msg)
    import tests.nav2_bags as nb

    saved = nb.TS
    nb.TS = ts
    try:
        p = bag.write_rosbag2(tmp_path / "odd")
    finally:
        nb.TS = saved
    got = read_bag(p, load_config())
    want = read_bag(straight_run().write_rosbag2(tmp_path / "plain"), load_config())
    assert got.clouds is not None and want.clouds is not None
    assert np.array_equal(got.clouds.x, want.clouds.x)


@pytest.mark.parametrize(
    ("case", "fault"),
    [
        ("no_belief", "not a Nav2 execution log: lacks /particle_cloud or /amcl_pose"),
        ("no_odometry", "lacks /odom or /tf"),
        ("unknown_type", "topic /particle_cloud has type 'std_msgs/msg/String'"),
        ("wrong_frame", "/amcl_pose: header frame 'odom', expected 'map'"),
        ("wrong_child", "/odom: child frame 'laser'"),
        ("not_cdr", "message encoding 'json'"),
    ],
)
def test_bad_bags_are_rejected_with_a_reason(tmp_path: Path, case: str, fault: str) -> None:
    bag = straight_run(with_cloud=case != "no_belief" and case != "unknown_type",
                       with_amcl=case != "no_belief")  # fmt: skip
    if case == "no_odometry":
        bag.msgs = [m for m in bag.msgs if m[1] != "/odom"]
    if case == "unknown_type":
        bag.types["/particle_cloud"] = "std_msgs/msg/String"
        bag.add(T0, "/particle_cloud", TS.types["std_msgs/msg/String"](data="hello"))
    if case == "wrong_frame":
        bag.msgs = [m for m in bag.msgs if m[1] != "/particle_cloud"]
        for i, (t, topic, msg) in enumerate(bag.msgs):
            if topic == "/amcl_pose":
                msg.header.frame_id = "odom"
                bag.msgs[i] = (t, topic, msg)
    if case == "wrong_child":
        for _, topic, msg in bag.msgs:
            if topic == "/odom":
                msg.child_frame_id = "laser"
    path = tmp_path / f"{case}.mcap"
    if case == "not_cdr":
        from mcap.writer import Writer

        with open(path, "wb") as f:
            w = Writer(f)
            w.start(profile="ros2", library="tests")
            sid = w.register_schema(name="nav_msgs/msg/Odometry", encoding="ros2msg", data=b"x")
            w.register_channel(topic="/odom", message_encoding="json", schema_id=sid)
            w.finish()  # type: ignore[no-untyped-call]
    else:
        bag.write_mcap(path)
    with pytest.raises(TraceError) as err:
        read_bag(path, load_config(), label=path.name)
    assert fault in str(err.value) and str(err.value).startswith(path.name)
    assert "\n" not in str(err.value)


def test_a_truncated_bag_gives_its_readable_prefix(tmp_path: Path) -> None:
    bag = straight_run(n=200)
    full = bag.write_mcap(tmp_path / "full.mcap")
    whole = read_bag(full, load_config())
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    part = read_bag(cut, load_config())
    assert part.partial is not None and "truncated" in part.partial
    assert part.clouds is not None and whole.clouds is not None
    assert 0 < len(part.clouds) < len(whole.clouds)
    assert np.array_equal(part.clouds.stamp, whole.clouds.stamp[: len(part.clouds)])
    # cut inside the first chunk: nothing readable
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:200])
    with pytest.raises(TraceError, match=r"truncated|corrupt"):
        read_bag(head, load_config())


def test_foreign_ros2_bags_name_the_topics_they_lack() -> None:
    for f in shared_mcaps("rosbag2"):
        assert is_bag(f), f
        with pytest.raises(TraceError) as err:
            read_bag(f, load_config(), label=f.name)
        text = str(err.value)
        assert text.startswith(f.name) and "\n" not in text
        assert "lacks /particle_cloud or /amcl_pose; /odom or /tf" in text, text


def test_the_mapping_renames_topics_and_refuses_unknown_keys(tmp_path: Path) -> None:
    (tmp_path / "rosbag.yaml").write_text("topics: {odom: /wheel/odometry}\nworld: depot\n")
    cfg = load_config(tmp_path)
    assert cfg.topics["odom"] == "/wheel/odometry" and cfg.topics["cmd_vel"] == "/cmd_vel"
    assert cfg.world == "depot"
    with pytest.raises(TraceError, match="unknown keys"):
        parse_config({"topic": {}}, "x.yaml")
    with pytest.raises(TraceError, match="evidence 'magic'"):
        BagConfig(topics={}, evidence="magic")


def test_odometry_read_at_fixed_offsets_matches_the_library(tmp_path: Path) -> None:
    # the reader unpacks odometry at the offsets of the first message it parsed field by field;
    # a message with other frame names (another layout) must be parsed afresh
    bag = straight_run(n=10)
    odd = TS.types["nav_msgs/msg/Odometry"]
    for t, topic, msg in list(bag.msgs):
        if topic == "/odom" and (t // 10**8) % 7 == 0:
            bag.add(t + 1, topic, odd(header=msg.header, child_frame_id="base_footprint",
                                      pose=msg.pose, twist=msg.twist))  # fmt: skip
    path = bag.write_rosbag2(tmp_path / "odom")
    got = read_bag(path, load_config())
    assert got.odom is not None
    from rosbags.highlevel import AnyReader

    want = []
    with AnyReader([path]) as r:
        for conn, _, raw in r.messages([c for c in r.connections if c.topic == "/odom"]):
            m: Any = r.deserialize(raw, conn.msgtype)
            st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            want.append((st, m.pose.pose.position.x, m.twist.twist.linear.x))
    want.sort(key=lambda w: w[0])
    want = [w for i, w in enumerate(want) if i == 0 or w[0] != want[i - 1][0]]  # a stamp once
    assert np.array_equal(got.odom.stamp, [w[0] for w in want])
    assert np.array_equal(got.odom.cols["x"], [w[1] for w in want])
    assert np.array_equal(got.odom.cols["vx"], [w[2] for w in want])


def _first_record(data: bytes, op: int) -> int:
    """Byte offset of the first record of opcode ``op`` in an MCAP file's data section."""
    pos = 8
    while data[pos] != op:
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    return pos


@pytest.mark.parametrize(
    ("field", "fault"),
    [
        ("record", "claims 4611686018427387904 bytes, past the end of the file"),
        ("compression", "claims a compression name of 4000000000 bytes, past its end"),
        ("records", "claims 4611686018427387904 bytes of records, past its end"),
        ("short_chunk", "shorter than its fixed fields"),
    ],
)
def test_lengths_in_records_are_checked_before_use(tmp_path: Path, field: str, fault: str) -> None:
    good = straight_run().write_mcap(tmp_path / "good.mcap").read_bytes()
    data = bytearray(good)
    at = _first_record(good, 0x06)  # the first chunk: every message is in one
    body = at + 9
    if field == "record":
        data[at + 1 : at + 9] = (1 << 62).to_bytes(8, "little")
    elif field == "compression":
        data[body + 28 : body + 32] = (4_000_000_000).to_bytes(4, "little")
    elif field == "records":
        n = int.from_bytes(good[body + 28 : body + 32], "little")
        data[body + 32 + n : body + 40 + n] = (1 << 62).to_bytes(8, "little")
    else:  # a chunk record 20 bytes long: its fixed fields do not fit
        data[at + 1 : at + 9] = (20).to_bytes(8, "little")
    bad = tmp_path / f"{field}.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(TraceError) as err:
        read_bag(bad, load_config(), label=bad.name)
    text = str(err.value)
    assert text.startswith(bad.name) and fault in text and "\n" not in text, text


def _with_action_goals(bag: Bag) -> Bag:
    # goal 1 at (3, 0): the client's request, the server's copy, its acceptance; goal 2 at
    # (5, 0), refused; goal 3 at (7, 0) from a second client, without a response recorded
    for t, kind, seq, x, client, ok in (
        (T0, 0, 1, 3.0, 1, True),
        (T0 + S // 100, 1, 1, 3.0, 1, True),
        (T0 + S // 50, 2, 1, 0.0, 1, True),
        (T0 + 2 * S, 0, 2, 5.0, 1, True),
        (T0 + 2 * S + S // 50, 2, 2, 0.0, 1, False),
        (T0 + 4 * S, 1, 1, 7.0, 2, True),
    ):
        bag.add(t, NAVIGATE_TOPIC, goal_event(t, kind, seq, x, 0.0, client=client, accepted=ok))
    return bag


def test_navigate_to_pose_goals_from_their_service_events(tmp_path: Path) -> None:
    bag = _with_action_goals(straight_run())  # and a /goal_pose at (8, 0) at T0
    for p in (bag.write_mcap(tmp_path / "a.mcap"), bag.write_rosbag2(tmp_path / "a")):
        got = read_bag(p, load_config())
        assert got.topics[NAVIGATE_TOPIC] == "nav2_msgs/action/NavigateToPose_SendGoal_Event"
        g = got.goals
        assert g is not None  # the action's goals, not /goal_pose's: one per accepted request
        assert g.stamp.tolist() == [T0, T0 + 4 * S]
        assert g.cols["x"].tolist() == [3.0, 7.0] and g.cols["node"].tolist() == [-1, -1]
    # without the action topic the goals are /goal_pose's
    plain = read_bag(straight_run().write_mcap(tmp_path / "plain.mcap"), load_config())
    assert plain.goals is not None and plain.goals.cols["x"].tolist() == [8.0]


def test_route_goals_by_graph_node_or_by_pose(tmp_path: Path) -> None:
    bag = straight_run()
    bag.add(T0, ROUTE_TOPIC, goal_event(T0, 0, 1, node=24))
    bag.add(T0 + S, ROUTE_TOPIC, goal_event(T0 + S, 0, 2, 4.0, 1.0, node=-1))  # use_poses
    got = read_bag(bag.write_mcap(tmp_path / "r.mcap"), load_config())
    assert got.goals is not None and got.goals.cols["node"].tolist() == [24, -1]
    assert got.goals.cols["x"][1] == 4.0 and np.isnan(got.goals.cols["x"][0])
    bag.add(T0 + 2 * S, ROUTE_TOPIC, goal_event(T0 + 2 * S, 0, 3, 1.0, 1.0, node=-1, frame="odom"))
    bad = bag.write_mcap(tmp_path / "odom.mcap")
    with pytest.raises(TraceError, match=f"{ROUTE_TOPIC}: goal pose frame 'odom'"):
        read_bag(bad, load_config(), label=bad.name)


def test_action_goals_under_rosbag2s_raw_action_schema(tmp_path: Path) -> None:
    # rosbag2 records an introspection topic's schema as the raw .action text (or none): the
    # reader then decodes the event with its own definition of the type
    raw = (
        f"{MSGDEF_SEP}ACTION: nav2_msgs/action/NavigateToPose\ngeometry_msgs/PoseStamped pose\n"
        "string behavior_tree\n---\nuint16 error_code\nstring error_msg\n---\n"
        "geometry_msgs/PoseStamped current_pose\n"
    )
    for enc, text in (("ros2msg", raw), ("unknown", "")):
        bag = _with_action_goals(straight_run())
        bag.schemas[NAVIGATE_TOPIC] = (enc, text)
        got = read_bag(bag.write_mcap(tmp_path / f"{enc}.mcap"), load_config())
        assert got.goals is not None and got.goals.cols["x"].tolist() == [3.0, 7.0]
