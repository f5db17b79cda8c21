"""Small real ROS 2 bags for tests, written by the rosbags library (rosbag2 folders) or by the
mcap writer with rosbags' CDR (bare ros2 MCAP): Nav2 topics with chosen contents."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.rosbag2.enums import StoragePlugin

from pipeline.formats.rosbag import NAVIGATE_EVENT, REFERENCE, ROUTE_EVENT, msgdef_text
from pipeline.stages.simulate_bag import send_goal_event

TS = REFERENCE
T = TS.types
S = 1_000_000_000
T0 = 1_711_843_200 * S  # 2024-03-31 00:00:00 UTC (Europe/Madrid springs forward at 01:00 UTC)


def header(t_ns: int, frame: str) -> Any:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // S, nanosec=t_ns % S), frame_id=frame
    )


def pose(x: float, y: float, yaw: float) -> Any:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
        ),
    )


def cloud(t_ns: int, xs: list[float], ys: list[float], yaws: list[float], ws: list[float],
          frame: str = "map") -> Any:  # fmt: skip
    parts = [
        T["nav2_msgs/msg/Particle"](pose=pose(x, y, a), weight=float(w))
        for x, y, a, w in zip(xs, ys, yaws, ws, strict=True)
    ]
    return T["nav2_msgs/msg/ParticleCloud"](header=header(t_ns, frame), particles=parts)


def amcl(t_ns: int, x: float, y: float, yaw: float, var: float = 0.04, frame: str = "map") -> Any:
    cov = np.zeros(36)
    cov[0] = cov[7] = var
    cov[35] = 0.01
    return T["geometry_msgs/msg/PoseWithCovarianceStamped"](
        header=header(t_ns, frame),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(x, y, yaw), covariance=cov),
    )


def odom(t_ns: int, x: float, y: float, yaw: float, v: float = 0.0, frame: str = "odom") -> Any:
    tw = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=float(v), y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return T["nav_msgs/msg/Odometry"](
        header=header(t_ns, frame),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose(x, y, yaw), covariance=np.zeros(36)
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)),
    )


def twist(v: float) -> Any:
    return T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=float(v), y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )


def goal(t_ns: int, x: float, y: float) -> Any:
    return T["geometry_msgs/msg/PoseStamped"](header=header(t_ns, "map"), pose=pose(x, y, 0.0))


def schema_text(name: str) -> str:
    """A type's ros2msg schema text as rosbag2 writes it (rosbags' generator knows no actions)."""
    return msgdef_text(TS, name)


goal_event = send_goal_event  # the simulator's, with the tests' choice of fields


NAVIGATE_TOPIC = "/navigate_to_pose/_action/send_goal/_service_event"
ROUTE_TOPIC = "/compute_and_track_route/_action/send_goal/_service_event"

TYPES = {
    "/particle_cloud": "nav2_msgs/msg/ParticleCloud",
    "/amcl_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    NAVIGATE_TOPIC: NAVIGATE_EVENT,
    ROUTE_TOPIC: ROUTE_EVENT,
}


@dataclass
class Bag:
    """Messages by topic: (log time ns, message object); types default to Nav2's."""

    msgs: list[tuple[int, str, Any]] = field(default_factory=list)
    types: dict[str, str] = field(default_factory=lambda: dict(TYPES))
    custom: dict[str, str] = field(default_factory=dict)
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)  # topic: encoding, text
    metadata_text: str | None = None  # the bare MCAP's rosbag2 record as given (default: custom)

    def add(self, t_ns: int, topic: str, msg: Any) -> None:
        self.msgs.append((t_ns, topic, msg))

    def topics(self) -> list[str]:
        return sorted({t for _, t, _ in self.msgs})

    def write_rosbag2(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        w = Rosbag2Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        for k, v in sorted(self.custom.items()):
            w.set_custom_data(k, v)
        w.open()
        conns = {t: self._connection(w, t) for t in self.topics()}
        for t_ns, topic, msg in sorted(self.msgs, key=lambda m: m[0]):
            w.write(conns[topic], t_ns, self._cdr(topic, msg))
        w.close()
        return path

    def _cdr(self, topic: str, msg: Any) -> bytes:
        """A message's CDR: serialized by rosbags, or given as bytes (hand-made payloads)."""
        return msg if isinstance(msg, bytes) else bytes(TS.serialize_cdr(msg, self.types[topic]))

    def _connection(self, w: Rosbag2Writer, topic: str) -> Any:
        name = self.types[topic]
        if "/action/" not in name:
            return w.add_connection(topic, name, typestore=TS)
        return w.add_connection(topic, name, msgdef=schema_text(name), rihs01=TS.hash_rihs01(name))

    def write_mcap(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            w = McapWriter(f)
            w.start(profile="ros2", library="tests")
            if self.custom or self.metadata_text is not None:  # as ros2 bag record stores it
                text = self.metadata_text or yaml.safe_dump({"custom_data": self.custom})
                w.add_metadata("rosbag2", {"serialized_metadata": text})
            ch = {}
            for t in self.topics():
                enc, text = self.schemas.get(t, ("ros2msg", schema_text(self.types[t])))
                sid = w.register_schema(name=self.types[t], encoding=enc, data=text.encode())
                ch[t] = w.register_channel(topic=t, message_encoding="cdr", schema_id=sid)
            for i, (t_ns, topic, msg) in enumerate(sorted(self.msgs, key=lambda m: m[0])):
                data = self._cdr(topic, msg)
                w.add_message(ch[topic], log_time=t_ns, publish_time=t_ns, sequence=i, data=data)
            w.finish()  # type: ignore[no-untyped-call]
        return path


def straight_run(
    t0: int = T0,
    n: int = 12,
    x0: float = 0.0,
    step_m: float = 0.25,
    dt_s: float = 0.6,
    with_cloud: bool = True,
    with_amcl: bool = True,
) -> Bag:
    """A robot driving east along y = 0 from x0: an AMCL update every step_m, odometry and
    cmd_vel at 20 Hz, a goal at the start; tight clouds around the true pose."""
    b = Bag(custom={"sitcost.world": "wean-lobby"})
    rng = np.random.default_rng(7)
    v = step_m / dt_s
    b.add(t0, "/goal_pose", goal(t0, 8.0, 0.0))
    t_end = t0 + int((n - 1) * dt_s * S)
    for t in range(t0, t_end + 1, S // 20):
        x = x0 + v * (t - t0) / S
        b.add(t, "/odom", odom(t, x - x0, 0.0, 0.0, v))
        b.add(t, "/cmd_vel", twist(v))
    for k in range(n):
        t = t0 + int(k * dt_s * S)
        x = x0 + k * step_m
        if with_cloud:
            xs = (x + rng.normal(0, 0.05, 50)).tolist()
            b.add(t, "/particle_cloud", cloud(t, xs, [0.0] * 50, [0.0] * 50, [0.02] * 50))
        if with_amcl:
            b.add(t, "/amcl_pose", amcl(t, x, 0.0, 0.0))
    return b
