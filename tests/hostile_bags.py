"""Hostile ROS 2 bags, each built from a small simulated bag (tests/nav2_bags.py) changed in one
way, with the words its one-line reason must hold. The classes (issue 28): YAML bombs and
garbage, paths that leave the bag, sizes past the caps, non-finite and degenerate values, what
is not a bag at all, and timing faults."""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tests.nav2_bags import T0, Bag, S, amcl, cloud, odom, straight_run, twist

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)
)  # 9^9 nodes in 300 bytes


@dataclass(frozen=True)
class Case:
    """A hostile input: ``make`` writes it under the raw folder; ``words`` are in its reason;
    ``status`` is its ingest outcome (rejected, or partial: salvaged with the reason)."""

    make: Callable[[Path], Path]
    words: tuple[str, ...]
    status: str = "rejected"


def metadata_yaml(text: str | bytes) -> Callable[[Path], Path]:
    def make(raw: Path) -> Path:
        p = straight_run().write_rosbag2(raw / "x")
        meta = p / "metadata.yaml"
        meta.write_bytes(text if isinstance(text, bytes) else text.encode())
        return p

    return make


def relative_paths(paths: object, outside: bool = False) -> Callable[[Path], Path]:
    """A good bag folder whose metadata names other files (an outside bag made to be found)."""

    def make(raw: Path) -> Path:
        p = straight_run().write_rosbag2(raw / "x")
        if outside:
            straight_run().write_mcap(raw.parent / "outside" / "secret.mcap")
        meta = (p / "metadata.yaml").read_text()
        own = next(
            line for line in meta.splitlines() if line.strip().startswith("- ") and ".mcap" in line
        )
        new = meta.replace(own, "").replace("relative_file_paths:", f"relative_file_paths: {paths}")
        (p / "metadata.yaml").write_text(new)
        return p

    return make


def symlink_out(raw: Path) -> Path:
    p = straight_run().write_rosbag2(raw / "x")
    outside = straight_run().write_mcap(raw.parent / "outside" / "linked.mcap")
    f = next(p.glob("*.mcap"))
    f.unlink()
    os.symlink(outside, f)
    return p


def mcap_record(text: str) -> Callable[[Path], Path]:
    def make(raw: Path) -> Path:
        b = straight_run()
        b.metadata_text = text
        return b.write_mcap(raw / "x.mcap")

    return make


def custom_world(ref: str) -> Callable[[Path], Path]:
    def make(raw: Path) -> Path:
        b = straight_run()
        b.custom = {"sitcost.world": ref}
        return b.write_rosbag2(raw / "x")

    return make


def cloud_cdr(t_ns: int, parts: np.ndarray, frame: str = "map") -> bytes:
    """A ParticleCloud's CDR made directly (rows x, y, z, qx, qy, qz, qw, weight): a big cloud
    without a Python object per particle."""
    name = frame.encode() + b"\0"
    head = b"\0\1\0\0" + struct.pack("<iII", t_ns // S, t_ns % S, len(name)) + name
    head += b"\0" * (-(len(head) - 4) % 4) + struct.pack("<I", parts.shape[0])
    head += b"\0" * (-(len(head) - 4) % 8)
    return head + np.ascontiguousarray(parts, dtype="<f8").tobytes()


def big_clouds(n_clouds: int, particles: int) -> Callable[[Path], Path]:
    """n_clouds clouds of the given size (constant rows: a few KB compressed each)."""

    def make(raw: Path) -> Path:
        b = straight_run(n=n_clouds, with_cloud=False)
        row = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0 / particles])
        parts = np.tile(row, (particles, 1))
        for k in range(n_clouds):
            t = T0 + int(k * 0.6 * S)
            b.add(t, "/particle_cloud", cloud_cdr(t, parts))
        return b.write_mcap(raw / "x.mcap")

    return make


def one_cloud(x: float = 1.0, qz: float = 0.0, qw: float = 1.0, w: float = 0.02,
              every: bool = False) -> Callable[[Path], Path]:  # fmt: skip
    """The good run with one cloud's (or, ``every``, each cloud's) first particle changed."""

    def make(raw: Path) -> Path:
        b = straight_run()
        clouds = [k for k, (_, topic, _) in enumerate(b.msgs) if topic == "/particle_cloud"]
        for k in clouds if every else clouds[3:4]:
            _, _, m = b.msgs[k]
            p = m.particles[0]
            p.pose.position.x, p.pose.orientation.z, p.pose.orientation.w = x, qz, qw
            p.weight = w
        return b.write_rosbag2(raw / "x")

    return make


def every_msg(topic: str, change: Callable[[int, object], object], n: int = 12,
              with_cloud: bool = True) -> Callable[[Path], Path]:  # fmt: skip
    """The good run with each message of one topic changed (``change(t, msg)``)."""

    def make(raw: Path) -> Path:
        b = straight_run(n=n, with_cloud=with_cloud)
        b.msgs = [(t, tp, change(t, m) if tp == topic else m) for t, tp, m in b.msgs]
        return b.write_rosbag2(raw / "x")

    return make


def odom_at(x: float, qw: float = 1.0) -> Callable[[int, object], object]:
    return lambda t, m: odom(t, x, 0.0, 0.0, 0.4) if qw == 1.0 else _odom_q(t, qw)


def _odom_q(t: int, qw: float) -> object:
    m = odom(t, 0.0, 0.0, 0.0, 0.4)
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = 0.0, qw
    return m


def nan_cov(t: int, m: object) -> object:
    a = amcl(t, 0.0, 0.0, 0.0)
    a.pose.covariance[0] = math.nan
    return a


def amcl_nan_once(raw: Path) -> Path:
    """Only AMCL poses (no clouds), one of them with a NaN position."""
    b = straight_run(with_cloud=False)
    k = [i for i, (_, tp, _) in enumerate(b.msgs) if tp == "/amcl_pose"][5]
    t, tp, _ = b.msgs[k]
    b.msgs[k] = (t, tp, amcl(t, math.nan, 0.0, 0.0))
    return b.write_rosbag2(raw / "x")


def duplicated(topic: str) -> Callable[[Path], Path]:
    """The good run with every message of one topic written twice (same stamp)."""

    def make(raw: Path) -> Path:
        b = straight_run()
        b.msgs += [(t + 1, tp, m) for t, tp, m in b.msgs if tp == topic]
        return b.write_rosbag2(raw / "x")

    return make


def cloud_back_ns(raw: Path) -> Path:
    """Clouds whose stamps go back by one nanosecond half way."""
    b = straight_run()
    k = 0
    for i, (t, tp, _m) in enumerate(b.msgs):
        if tp == "/particle_cloud":
            k += 1
            if k == 7:
                prev = T0 + int(5 * 0.6 * S)
                b.msgs[i] = (t, tp, cloud(prev - 1, [1.5] * 5, [0.0] * 5, [0.0] * 5, [0.2] * 5))
    return b.write_rosbag2(raw / "x")


def recursive_schema(raw: Path) -> Path:
    b = straight_run()
    b.schemas["/particle_cloud"] = (
        "ros2msg",
        "std_msgs/Header header\nnav2_msgs/ParticleCloud[] particles\n"
        "================================================================================\n"
        "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
    )
    return b.write_mcap(raw / "x.mcap")


def many_topics(raw: Path) -> Path:
    b = Bag()
    for i in range(300):
        topic = f"/sensor_{i:03d}_with_a_rather_long_name"
        b.types[topic] = "geometry_msgs/msg/Twist"
        b.add(T0 + i, topic, twist(0.1))
    return b.write_mcap(raw / "x.mcap")


def folder_with(names: tuple[str, ...]) -> Callable[[Path], Path]:
    def make(raw: Path) -> Path:
        p = raw / "x"
        p.mkdir(parents=True)
        for n in names:
            straight_run().write_mcap(p / n) if n.endswith(".mcap") else (p / n).write_bytes(
                b"SQLite"
            )
        return p

    return make


def db3_file(raw: Path) -> Path:
    p = raw / "x.db3"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(b"SQLite format 3\0")
    return p


CASES: dict[str, Case] = {
    # YAML: one bounded loader for every YAML read
    "meta-bomb": Case(metadata_yaml(BOMB), ("metadata.yaml", "anchor bomb")),
    "meta-binary": Case(metadata_yaml(b"\xff\xfe\x00\x01" * 64), ("metadata.yaml", "UTF-8")),
    "meta-deep": Case(metadata_yaml("a: " + "[" * 200 + "]" * 200), ("nested deeper",)),
    "meta-huge": Case(metadata_yaml("# " + "x" * (9 << 20)), ("over the limit",)),
    "meta-garbage": Case(metadata_yaml("rosbag2_bagfile_information: [1, 2"), ("not valid YAML",)),
    "meta-list": Case(metadata_yaml("- a\n- b\n"), ("malformed",)),
    "record-bomb": Case(mcap_record(BOMB), ("rosbag2 metadata record", "anchor bomb")),
    # the path rule: nothing outside the bag folder is opened
    "path-parent": Case(
        relative_paths("['../../outside/secret.mcap']", True), ("leaves the bag folder",)
    ),
    "path-absolute": Case(relative_paths("['/etc/passwd']"), ("leaves the bag folder",)),
    "path-string": Case(relative_paths("x_0.mcap"), ("must be a list",)),
    "path-symlink": Case(symlink_out, ("leads outside the bag folder",)),
    "world-path": Case(custom_world("/etc/passwd"), ("is not a world name",)),
    "world-parent": Case(custom_world("../../outside/w"), ("is not a world name",)),
    # caps, in the config
    "particles": Case(big_clouds(2, 60_000), ("max_particles", "60000")),
    "many-chunks": Case(big_clouds(40, 40_000), ("max_bag_bytes",)),
    # non-finite and degenerate values: the message is dropped, the bag says so
    "cloud-nan": Case(one_cloud(x=math.nan), ("dropped 1 of 12 /particle_cloud",), "partial"),
    "cloud-inf": Case(one_cloud(x=math.inf), ("dropped 1 of 12 /particle_cloud",), "partial"),
    "cloud-far": Case(one_cloud(x=1e300), ("dropped 1 of 12 /particle_cloud",), "partial"),
    "cloud-zero-quat": Case(one_cloud(qw=0.0), ("dropped 1 of 12 /particle_cloud",), "partial"),
    "cloud-nan-quat": Case(one_cloud(qz=math.nan), ("dropped 1 of 12 /particle_cloud",), "partial"),
    "cloud-nan-weight": Case(one_cloud(w=math.nan), ("dropped 1 of 12",), "partial"),
    "clouds-all-nan": Case(one_cloud(x=math.nan, every=True), ("dropped 12 of 12",), "partial"),
    "odom-nan": Case(
        every_msg("/odom", odom_at(math.nan)), ("no odometry", "dropped 133 of 133 /odom")
    ),
    "odom-zero-quat": Case(every_msg("/odom", odom_at(0.0, qw=0.0)), ("no odometry", "degenerate")),
    "amcl-nan-cov": Case(every_msg("/amcl_pose", nan_cov, with_cloud=False), ("no usable AMCL",)),
    "amcl-one-nan": Case(amcl_nan_once, ("dropped 1 of 12 /amcl_pose",), "partial"),
    "cmd-vel-1e6": Case(every_msg("/cmd_vel", lambda t, m: twist(4.4e5)), ("max_speed_m_s = 10",)),
    "cloud-empty": Case(
        every_msg("/particle_cloud", lambda t, m: cloud(t, [], [], [], [])), ("no particles",)
    ),
    "recursive-schema": Case(recursive_schema, ("/particle_cloud", "nested too deep")),
    # what is not a bag: each a reject with its reason
    "no-metadata": Case(folder_with(("x_0.mcap",)), ("no metadata.yaml", "x_0.mcap")),
    "empty-folder": Case(folder_with(()), ("no metadata.yaml", "empty")),
    "db3": Case(db3_file, ("SQLite", "ros2 bag convert")),
    "many-topics": Case(many_topics, ("not a Nav2 execution log",)),
    # timing: a stamp once, a step back named in ns
    "cloud-back-1ns": Case(cloud_back_ns, ("goes back by 1 ns",), "partial"),
}
# inputs that must give the good run's own steps (a repeated message is the same sample)
SAME_AS_GOOD = {"dup-cloud": duplicated("/particle_cloud"), "dup-odom": duplicated("/odom")}
