"""A simulated run written as a Navigation2 robot's ROS 2 bag (rosbag2 folder or bare MCAP).

The run is the simulator's (stages/simulate.py: the same task, obstacles, schedule and true
state sequence); its steps are rendered as continuous motion and logged as Nav2 with AMCL logs
it, in CDR (fixed-layout topics by NumPy records, ``FixedCdr``: four times faster than
building ``rosbags`` message objects, and the same bytes; the rest through ``rosbags``):
- the true pose moves in a straight line from cell centre to cell centre at the commanded
  speed during a forward step and then waits (a slowed step is a wait: ``cmd_vel`` 0), and
  turns in place during a turn step;
- ``/odom`` (nav_msgs/Odometry) and ``/tf`` (odom -> base_link) at 20 Hz: the true motion in
  the odom frame with a small scale error and heading drift; ``/cmd_vel`` (Twist) at 20 Hz;
- AMCL on its update rule (moved ``UPDATE_MIN_D`` or turned ``UPDATE_MIN_A`` since the last
  update): ``/particle_cloud`` (nav2_msgs/ParticleCloud) around an estimate whose error is a
  slow random walk, with an occasional split (part of the cloud a metre or two off), and
  ``/amcl_pose`` (PoseWithCovarianceStamped, the cloud's mean and covariance);
- each leg's goal when the leg starts, as the recipe's ``bag_goals`` say: ``/goal_pose``
  (PoseStamped), and/or the action goals a Nav2 program sends, as service introspection
  events (NavigateToPose, nav2_route's ComputeAndTrackRoute by graph node id);
- the truth channel beside it, ``/sitcost/truth`` (sitcost_msgs/TruePose) at every update.
Stamps are true UTC: the run's local start time in the world's time zone (model/clock.py).
Same run spec -> byte-identical bag.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys.store import Typestore

from pipeline.core.atomic import replacing, replacing_dir
from pipeline.formats.rosbag import (
    NAVIGATE_EVENT,
    REFERENCE,
    ROUTE_EVENT,
    load_config,
    msgdef_text,
)
from pipeline.model.datasets import RunSpec
from pipeline.model.pomdp import FORWARD, LEFT, RIGHT
from pipeline.model.poses import state_pose, states_of, wrap
from pipeline.stages.simulate import SimulatedRun, simulate_run

RATE_HZ = 20.0  # odometry, tf and cmd_vel
UPDATE_MIN_D = 0.25  # AMCL update_min_d, m
UPDATE_MIN_A = 0.2  # AMCL update_min_a, rad
PARTICLES = 200  # particles per cloud (Nav2's min_particles is 500; fewer keep bags small)
CLOUD_SIGMA = (0.18, 0.06)  # spread of the cloud around the estimate: m, rad
ESTIMATE_SIGMA = (0.08, 0.03)  # stationary error of AMCL's estimate: m, rad
ESTIMATE_KEEP = 0.85  # AR(1) coefficient of the estimate error per update
SPLIT_P = 0.04  # probability that an update's cloud is split
SPLIT_SHARE = (0.2, 0.45)  # share of the particles in the wrong part of a split cloud
ODOM_SCALE_SIGMA = 0.01  # odometry's distance scale error, per run
ODOM_DRIFT_SIGMA = 0.0005  # odometry's heading drift per sample, rad
FORMATS = ("rosbag2", "ros2-mcap")
MAP, ODOM, BASE = "map", "odom", "base_link"
S = 1_000_000_000
# A send_goal call as service introspection logs it (`ros2 bag record --all-actions`): the
# client's request sent, the server's request received, its response sent, the client's
# response received, these many ns after the call; the route goal follows the navigator's.
EVENT_NS = (0, 200_000, 500_000, 700_000)
ROUTE_AFTER_NS = 1_000_000
PROGRAM_GID, NAVIGATOR_GID = 7, 11  # client gids: the fleet program, bt_navigator's route client


@dataclass(frozen=True)
class Motion:
    """The true continuous motion of a run, piecewise: segment i runs from ``t0[i]`` (UTC ns);
    the pose moves from (x0, y0, yaw0) to (x1, y1, yaw1) until ``t_move[i]``, then waits until
    the next segment; ``v``, ``w`` are the commands while moving (m/s, rad/s)."""

    t0: np.ndarray
    t_move: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    yaw0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    yaw1: np.ndarray
    v: np.ndarray
    w: np.ndarray
    slowdown: np.ndarray
    t_end: int

    def at(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """True x, y, yaw, commanded v, w and slowdown at instants t (n,) UTC ns."""
        i = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        span = np.maximum(self.t_move[i] - self.t0[i], 1)
        f = np.clip((t - self.t0[i]) / span, 0.0, 1.0)
        moving = t < self.t_move[i]
        x = self.x0[i] + f * (self.x1[i] - self.x0[i])
        y = self.y0[i] + f * (self.y1[i] - self.y0[i])
        yaw = wrap(self.yaw0[i] + f * wrap(self.yaw1[i] - self.yaw0[i]))
        return (
            x,
            y,
            yaw,
            np.where(moving, self.v[i], 0.0),
            np.where(moving, self.w[i], 0.0),
            self.slowdown[i],
        )


def motion(sim: SimulatedRun) -> Motion:
    """The continuous rendering of a simulated run's true states (see the module docstring)."""
    steps = sim.steps
    states = np.array([s.true_state for s in steps], dtype=np.int64)
    x, y, yaw = state_pose(sim.model, states)
    t = np.array([s.t_ns for s in steps], dtype=np.int64)  # the simulator's steps: UTC ns
    speed = sim.speed_cm_s / 100.0
    turn_s = sim.model.world.robot.turn_s
    n = len(steps) - 1
    t0 = t[:-1].copy()
    t_move = t[1:].copy()
    v = np.zeros(n)
    w = np.zeros(n)
    for k in range(1, len(steps)):
        a = steps[k].action
        dur = max(t[k] - t[k - 1], 1)
        if a == FORWARD:
            dist = float(np.hypot(x[k] - x[k - 1], y[k] - y[k - 1]))
            move_ns = min(dur, round(dist / speed * 1e9)) if dist > 0 else dur
            t_move[k - 1] = t[k - 1] + move_ns
            v[k - 1] = speed
        elif a in (LEFT, RIGHT):
            w[k - 1] = float(wrap(yaw[k] - yaw[k - 1])) / turn_s
    return Motion(
        t0=t0,
        t_move=t_move,
        x0=x[:-1],
        y0=y[:-1],
        yaw0=yaw[:-1],
        x1=x[1:],
        y1=y[1:],
        yaw1=yaw[1:],
        v=v,
        w=w,
        slowdown=np.array([s.slowdown for s in steps[1:]], dtype=np.float64),
        t_end=int(t[-1]),
    )


CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: plain CDR, little endian


class FixedCdr:
    """CDR of a message type whose strings are constants and whose arrays have a fixed length:
    one NumPy record per message, so a whole topic is encoded with a few vector operations.
    Laid out by the CDR rules (each primitive aligned to its size from the start of the
    payload, after the 4-byte encapsulation header); tests check it against rosbags'
    serialize_cdr message by message."""

    def __init__(self, fields: list[tuple[str, str, int]]) -> None:
        # fields: (name, kind, count); kind "str" takes its constant text as the name
        names: list[str] = []
        formats: list[Any] = []
        offsets: list[int] = []
        self.constants: dict[str, Any] = {}
        pos = 0  # offset in the payload
        for i, (name, kind, count) in enumerate(fields):
            if kind == "str":
                pos += -pos % 4
                text = name.encode() + b"\0"
                self.constants[f"_n{i}"] = len(text)
                self.constants[f"_s{i}"] = text
                names += [f"_n{i}", f"_s{i}"]
                formats += ["<u4", f"S{len(text)}"]
                offsets += [4 + pos, 8 + pos]
                pos += 4 + len(text)
                continue
            size = np.dtype(kind).itemsize
            pos += -pos % size
            names.append(name)
            formats.append((f"<{kind}", (count,)) if count > 1 else f"<{kind}")
            offsets.append(4 + pos)
            pos += size * count
        self.dtype = np.dtype(
            {
                "names": ["_cdr", *names],
                "formats": ["S4", *formats],
                "offsets": [0, *offsets],
                "itemsize": 4 + pos,
            }
        )

    def encode(self, n: int, **cols: Any) -> list[bytes]:
        """n messages from per-field columns (scalars broadcast): their CDR bytes, in order."""
        rec = np.zeros(n, dtype=self.dtype)
        rec["_cdr"] = CDR_LE
        for k, v in self.constants.items():
            rec[k] = v
        for k, v in cols.items():
            rec[k] = v
        buf = rec.tobytes()
        size = self.dtype.itemsize
        return [buf[i : i + size] for i in range(0, n * size, size)]


def _header(frame: str) -> list[tuple[str, str, int]]:
    return [("sec", "i4", 1), ("nanosec", "u4", 1), (frame, "str", 0)]


_POSE = [("pos", "f8", 3), ("quat", "f8", 4)]
ODOMETRY = FixedCdr(
    [*_header("odom"), ("base_link", "str", 0), *_POSE, ("pose_cov", "f8", 36),
     ("twist", "f8", 6), ("twist_cov", "f8", 36)]
)  # fmt: skip
TF_ONE = FixedCdr(
    [("count", "u4", 1), *_header("odom"), ("base_link", "str", 0), ("trans", "f8", 3),
     ("quat", "f8", 4)]
)  # fmt: skip
TWIST = FixedCdr([("twist", "f8", 6)])
CLOUD = FixedCdr([*_header("map"), ("count", "u4", 1), ("particles", "f8", PARTICLES * 8)])
POSE_COV = FixedCdr([*_header("map"), *_POSE, ("cov", "f8", 36)])
TRUTH = FixedCdr(
    [*_header("map"), ("state", "i4", 1), ("cell", "i4", 1), ("heading", "i4", 1),
     ("slowdown", "f8", 1), *_POSE]
)  # fmt: skip


def _stamps(t: np.ndarray) -> dict[str, np.ndarray]:
    t = np.asarray(t, dtype=np.int64)
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def _quats(yaw: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w of headings yaw (as _quat, element by element)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    q = np.zeros((yaw.size, 4))
    q[:, 2], q[:, 3] = np.sin(yaw / 2), np.cos(yaw / 2)
    return q


def _quat(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}


class _Msgs:
    """Builds rosbags message objects from plain values."""

    def __init__(self, ts: Typestore) -> None:
        self.ts = ts
        T = ts.types
        self.Time, self.Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
        self.Point, self.Quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        self.Pose, self.Vec = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Vector3"]
        self.T = T

    def header(self, t_ns: int, frame: str) -> Any:
        return self.Header(
            stamp=self.Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)),
            frame_id=frame,
        )

    def pose(self, x: float, y: float, yaw: float) -> Any:
        return self.Pose(
            position=self.Point(x=float(x), y=float(y), z=0.0), orientation=self.Quat(**_quat(yaw))
        )


def send_goal_event(
    t_ns: int,
    kind: int,
    seq: int,
    x: float = 0.0,
    y: float = 0.0,
    *,
    client: int = 1,
    accepted: bool = True,
    node: int | None = None,
    frame: str = "map",
    uuid: np.ndarray | None = None,
) -> Any:
    """A send_goal service event of NavigateToPose (``node`` None) or ComputeAndTrackRoute
    (goal by graph ``node``; by pose when it is -1). ``kind``: ServiceEventInfo event_type
    (0 request sent, 1 received, 2 response sent, 3 received); ``client`` fills the client gid,
    ``uuid`` (16 bytes) the goal id (default: ``seq`` repeated)."""
    T = REFERENCE.types
    route = node is not None
    name = "ComputeAndTrackRoute" if route else "NavigateToPose"
    A = f"nav2_msgs/action/{name}"
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // S, nanosec=t_ns % S)
    info = T["service_msgs/msg/ServiceEventInfo"](
        event_type=kind,
        stamp=stamp,
        client_gid=np.full(16, client, dtype=np.uint8),
        sequence_number=seq,
    )
    head = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    mk = _Msgs(REFERENCE)
    ps = T["geometry_msgs/msg/PoseStamped"](header=head, pose=mk.pose(x, y, 0.0))
    if route:
        empty = T["geometry_msgs/msg/PoseStamped"](header=mk.header(0, ""), pose=mk.pose(0, 0, 0))
        goal = T[f"{A}_Goal"](start_id=0, start=empty, goal_id=max(node or 0, 0), goal=ps,
                              use_start=False, use_poses=node == -1)  # fmt: skip
    else:
        goal = T[f"{A}_Goal"](pose=ps, behavior_tree="")
    gid = np.full(16, seq, dtype=np.uint8) if uuid is None else uuid
    uid = T["unique_identifier_msgs/msg/UUID"](uuid=gid)
    req = [T[f"{A}_SendGoal_Request"](goal_id=uid, goal=goal)] if kind < 2 else []
    res = [T[f"{A}_SendGoal_Response"](accepted=accepted, stamp=stamp)] if kind >= 2 else []
    return T[f"{A}_SendGoal_Event"](info=info, request=req, response=res)


def goal_messages(
    sim: SimulatedRun, topics: dict[str, str]
) -> list[tuple[int, int, str, str, bytes]]:
    """Each leg's goal as the run's recipe sends it (``RunSpec.bag_goals``): on /goal_pose,
    as a NavigateToPose action goal of the fleet program to the navigator, and as the
    navigator's ComputeAndTrackRoute goal to nav2_route naming the goal's graph node (its
    nav2 id; by pose where the world has none), each call as its four introspection events."""
    world = sim.model.world
    which = sim.run.bag_goals
    rng = np.random.Generator(np.random.PCG64([sim.run.seed, 0x60A1]))  # goal UUIDs only
    out: list[tuple[int, int, str, str, bytes]] = []
    mk = _Msgs(REFERENCE)
    leg = -1
    for st in sim.steps:
        if st.leg.index == leg:
            continue
        leg, t = st.leg.index, int(st.t_ns)
        node = world.nodes[st.leg.goal]
        if "goal_pose" in which:
            typ = "geometry_msgs/msg/PoseStamped"
            msg = mk.T[typ](header=mk.header(t, MAP), pose=mk.pose(node.x, node.y, 0.0))
            out.append((t, 0, topics["goal"], typ, bytes(REFERENCE.serialize_cdr(msg, typ))))
        calls: list[tuple[str, str, int, int, int | None]] = []
        if "navigate_to_pose" in which:
            calls.append(("navigate_to_pose", NAVIGATE_EVENT, t, PROGRAM_GID, None))
        if "route_goal" in which:
            by_id = node.nav2_id if node.nav2_id >= 0 else -1
            calls.append(("route_goal", ROUTE_EVENT, t + ROUTE_AFTER_NS, NAVIGATOR_GID, by_id))
        for role, typ, t_call, gid, target in calls:
            uuid = rng.integers(0, 256, 16, dtype=np.uint8)
            for kind, dt in enumerate(EVENT_NS):
                ev = send_goal_event(t_call + dt, kind, leg + 1, node.x, node.y, client=gid,
                                     node=target, frame=MAP, uuid=uuid)  # fmt: skip
                data = bytes(REFERENCE.serialize_cdr(ev, typ))
                out.append((t_call + dt, 0, topics[role], typ, data))
    return out


def bag_messages(
    sim: SimulatedRun, cfg_topics: dict[str, str] | None = None
) -> tuple[list[tuple[int, int, str, str, bytes]], dict[str, str]]:
    """The messages of a run's bag, sorted: (log time ns, order, topic, type, CDR bytes), and
    the bag's custom data (world, hash, seed, time zone)."""
    topics = cfg_topics or load_config().topics
    world = sim.model.world
    tz = world.timezone
    start = int(sim.steps[0].t_ns)  # UTC: the run's local start in the world's zone
    mo = motion(sim)
    rng = np.random.Generator(np.random.PCG64([sim.run.seed, 0xBA6]))
    out: list[tuple[int, int, str, str, bytes]] = []

    def add(ts: np.ndarray, order: int, role: str, typ: str, data: list[bytes]) -> None:
        topic = topics[role]
        out.extend((t, order, topic, typ, d) for t, d in zip(ts.tolist(), data, strict=True))

    # 20 Hz samples: odometry, tf, cmd_vel
    period = round(1e9 / RATE_HZ)
    ts = np.arange(start, mo.t_end + period, period, dtype=np.int64)
    x, y, yaw, v, w, _ = mo.at(ts)
    scale = 1.0 + float(rng.normal(0.0, ODOM_SCALE_SIGMA))
    drift = np.cumsum(rng.normal(0.0, ODOM_DRIFT_SIGMA, ts.size))
    c0, s0 = np.cos(-yaw[0]), np.sin(-yaw[0])
    dx, dy = (x - x[0]) * scale, (y - y[0]) * scale
    ox, oy = c0 * dx - s0 * dy, s0 * dx + c0 * dy
    # heading drift turns the odometry frame slowly about the start
    ox, oy = np.cos(drift) * ox - np.sin(drift) * oy, np.sin(drift) * ox + np.cos(drift) * oy
    oyaw = wrap(yaw - yaw[0] + drift)
    odom_cov = np.diag([0.001, 0.001, 1e6, 1e6, 1e6, 0.003]).ravel()
    n = ts.size
    pos = np.column_stack([ox, oy, np.zeros(n)])
    quat = _quats(oyaw)
    twist = np.zeros((n, 6))
    twist[:, 0], twist[:, 5] = v, w
    stamps = _stamps(ts)
    add(ts, 1, "odom", "nav_msgs/msg/Odometry",
        ODOMETRY.encode(n, **stamps, pos=pos, quat=quat, pose_cov=odom_cov, twist=twist,
                        twist_cov=odom_cov))  # fmt: skip
    add(ts, 2, "tf", "tf2_msgs/msg/TFMessage",
        TF_ONE.encode(n, count=1, **stamps, trans=pos, quat=quat))  # fmt: skip
    add(ts, 3, "cmd_vel", "geometry_msgs/msg/Twist", TWIST.encode(n, twist=twist))

    out.extend(goal_messages(sim, topics))

    # AMCL: updates on its rule, evaluated at the odometry samples
    upd = [0]
    lx, ly, lyaw = ox[0], oy[0], oyaw[0]
    for i in range(1, ts.size):
        if (
            np.hypot(ox[i] - lx, oy[i] - ly) >= UPDATE_MIN_D
            or abs(wrap(oyaw[i] - lyaw)) >= UPDATE_MIN_A
        ):
            upd.append(i)
            lx, ly, lyaw = ox[i], oy[i], oyaw[i]
    ux, uy, uyaw, _, _, uslow = mo.at(ts[upd])
    true_states = states_of(sim.model, ux, uy, uyaw)
    err = np.zeros(3)
    keep = ESTIMATE_KEEP
    innov = np.sqrt(1 - keep * keep) * np.array([*[ESTIMATE_SIGMA[0]] * 2, ESTIMATE_SIGMA[1]])
    m = len(upd)
    parts = np.zeros((m, PARTICLES, 8))  # per particle: position x y z, quaternion, weight
    apose = np.zeros((m, 7))
    acov = np.zeros((m, 36))
    for j in range(m):
        err = keep * err + rng.normal(0.0, 1.0, 3) * innov
        ex, ey, eyaw = ux[j] + err[0], uy[j] + err[1], uyaw[j] + err[2]
        px = rng.normal(ex, CLOUD_SIGMA[0], PARTICLES)
        py = rng.normal(ey, CLOUD_SIGMA[0], PARTICLES)
        pyaw = wrap(rng.normal(eyaw, CLOUD_SIGMA[1], PARTICLES))
        if rng.random() < SPLIT_P:
            k = int(PARTICLES * rng.uniform(*SPLIT_SHARE))
            off = rng.uniform(1.0, 2.0) * rng.choice([-1.0, 1.0])
            px[:k] += off * np.cos(eyaw)
            py[:k] += off * np.sin(eyaw)
        d2 = ((px - ex) ** 2 + (py - ey) ** 2) / (2 * CLOUD_SIGMA[0]) ** 2
        wts = np.exp(-0.5 * d2)
        wts /= wts.sum()
        parts[j, :, 0], parts[j, :, 1] = px, py
        parts[j, :, 3:7] = _quats(pyaw)
        parts[j, :, 7] = wts
        mx, my = float(wts @ px), float(wts @ py)
        myaw = float(np.arctan2(wts @ np.sin(pyaw), wts @ np.cos(pyaw)))
        apose[j, :2] = mx, my
        apose[j, 3:] = _quats(np.array([myaw]))[0]
        cov = acov[j]
        cov[0] = float(wts @ (px - mx) ** 2)
        cov[1] = cov[6] = float(wts @ ((px - mx) * (py - my)))
        cov[7] = float(wts @ (py - my) ** 2)
        cov[35] = float(wts @ wrap(pyaw - myaw) ** 2)
    tu = ts[upd]
    us = _stamps(tu)
    add(tu, 4, "particle_cloud", "nav2_msgs/msg/ParticleCloud",
        CLOUD.encode(m, **us, count=PARTICLES, particles=parts.reshape(m, -1)))  # fmt: skip
    add(tu, 5, "amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped",
        POSE_COV.encode(m, **us, pos=apose[:, :3], quat=apose[:, 3:], cov=acov))  # fmt: skip
    ts_ = true_states.astype(np.int64)
    add(tu, 6, "truth", "sitcost_msgs/msg/TruePose",
        TRUTH.encode(m, **us, state=ts_, cell=sim.model.state_cell[ts_],
                     heading=sim.model.state_heading[ts_], slowdown=uslow,
                     pos=np.column_stack([ux, uy, np.zeros(m)]), quat=_quats(uyaw)))  # fmt: skip
    out.sort(key=lambda r: (r[0], r[1]))
    custom = {
        "sitcost.trace": sim.run.trace,
        # a log names its world, never a path to open: a world read from a file by its hash
        "sitcost.world": world.hash if Path(sim.run.world).suffix else sim.run.world,
        "sitcost.world_hash": world.hash,
        "sitcost.seed": str(sim.run.seed),
        "sitcost.timezone": tz,
        "sitcost.commanded_speed_cm_s": repr(sim.speed_cm_s),
        "sitcost.outcome": sim.meta.extra.get("outcome", ""),
    }
    return out, custom


def write_bag(sim: SimulatedRun, out_dir: Path, fmt: str = "rosbag2") -> Path:
    """Write a run's bag atomically: ``out_dir/<trace>/`` (rosbag2: metadata.yaml + MCAP) or
    ``out_dir/<trace>.mcap`` (a bare ROS 2 MCAP file); returns its path."""
    msgs, custom = bag_messages(sim)
    ts = REFERENCE
    if fmt == "rosbag2":
        path = Path(out_dir) / sim.run.trace
        with replacing_dir(path) as tmp:
            w = Rosbag2Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
            w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            for k, val in sorted(custom.items()):
                w.set_custom_data(k, val)
            w.open()
            conns: dict[str, Any] = {}
            for topic, typ in _topics(msgs):
                if "/action/" in typ:  # rosbags generates no action type's definition
                    conns[topic] = w.add_connection(
                        topic, typ, msgdef=msgdef_text(ts, typ), rihs01=ts.hash_rihs01(typ)
                    )
                else:
                    conns[topic] = w.add_connection(topic, typ, typestore=ts)
            for t, _, topic, _typ, msg in msgs:
                w.write(conns[topic], t, msg)
            w.close()
        return path
    if fmt != "ros2-mcap":
        raise ValueError(f"bag format {fmt!r} not one of {FORMATS}")
    path = Path(out_dir) / f"{sim.run.trace}.mcap"
    with replacing(path) as tmp, open(tmp, "wb") as stream:
        mw = McapWriter(stream, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        mw.start(profile="ros2", library="sitcost")
        chans: dict[str, int] = {}
        for topic, typ in _topics(msgs):
            if "/action/" in typ:
                text = msgdef_text(ts, typ)
            else:
                text, _ = ts.generate_msgdef(typ, ros_version=2)
            sid = mw.register_schema(name=typ, encoding="ros2msg", data=text.encode())
            chans[topic] = mw.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        mw.add_metadata("rosbag2", {"serialized_metadata": _custom_yaml(custom)})
        for seq, (t, _, topic, _typ, msg) in enumerate(msgs):
            mw.add_message(
                chans[topic],
                log_time=t,
                publish_time=t,
                sequence=seq,
                data=msg,
            )
        mw.finish()  # type: ignore[no-untyped-call]
    return path


def _topics(msgs: list[tuple[int, int, str, str, Any]]) -> list[tuple[str, str]]:
    seen: dict[str, str] = {}
    for _, _, topic, typ, _ in msgs:
        seen.setdefault(topic, typ)
    return sorted(seen.items())


def _custom_yaml(custom: dict[str, str]) -> str:
    import yaml

    return str(yaml.safe_dump({"custom_data": dict(sorted(custom.items()))}, sort_keys=True))


def simulate_bag(run: RunSpec, out_dir: Path, fmt: str = "rosbag2") -> Path:
    """Simulate one run and write it as a Nav2 bag; same spec -> byte-identical output."""
    return write_bag(simulate_run(run), out_dir, fmt)
