"""One decoder per role: a function that decodes one message of a channel into the collector,
checking its frames. Where the channel's type has the reference layout, its CDR is read directly
(a particle cloud as one NumPy view); otherwise the library deserializes it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.records import Channel, Schema
from rosbags.typesys.store import Typestore

from pipeline.core.errors import TraceError
from pipeline.formats.rosbag.cdr import D1, D7, I2, Cdr, checked_yaw, particle_array
from pipeline.formats.rosbag.config import ROLE_TYPES, BagConfig
from pipeline.formats.rosbag.typestore import has_particles, is_reference_layout

REQUEST_EVENTS = (0, 1)  # service_msgs/msg/ServiceEventInfo: REQUEST_SENT, REQUEST_RECEIVED


class Collect:
    """Per role, decoded rows (lists of tuples), in file order."""

    def __init__(self) -> None:
        self.rows: dict[str, list[tuple[Any, ...]]] = {r: [] for r in ROLE_TYPES}
        self.cloud_arrays: list[np.ndarray] = []
        # /tf is decoded only where /odom is not recorded: kept raw until the end
        self.tf_raw: list[tuple[bytes, int, Decoder]] = []


Decoder = Callable[[bytes, int, Collect], None]


@dataclass(frozen=True)
class _Ctx:
    """What a role's decoder knows of its channel."""

    role: str
    msgtype: str
    fast: bool  # the type has the reference layout: CDR read directly
    ts: Typestore
    cfg: BagConfig
    label: str
    topic: str

    def frame_ok(self, frame: str, want: str, what: str) -> None:
        if frame != want:
            raise TraceError(self.label, f"{self.topic}: {what} frame {frame!r}, expected {want!r}")

    def des(self, data: bytes) -> Any:
        """The library's decoding of one message (a message dataclass of the bag's type)."""
        return self.ts.deserialize_cdr(data, self.msgtype)


def channel_decoder(
    ch: Channel,
    role: str,
    schemas: dict[int, Schema],
    store: Typestore,
    cfg: BagConfig,
    label: str,
) -> Decoder:
    """The decoder of a needed channel (its type parsed from its schema record into store)."""
    sch = schemas[ch.schema_id]
    if sch.name not in store.fielddefs:
        raise TraceError(label, f"topic {ch.topic}: type {sch.name} not defined by its schema")
    fast = is_reference_layout(store, sch.name)
    if role == "truth" or (not fast and role == "particle_cloud" and not has_particles(store)):
        fast = False
    fn = _BUILDERS[role](_Ctx(role, sch.name, fast, store, cfg, label, ch.topic))
    return _later(fn) if role == "tf" else fn


def _later(fn: Decoder) -> Decoder:
    def keep(data: bytes, log_time: int, out: Collect) -> None:
        out.tf_raw.append((data, log_time, fn))

    return keep


def _cloud(c: _Ctx) -> Decoder:
    cap = c.cfg.max_particles

    def capped(n: int, about: str = "") -> None:
        if n > cap + (64 if about else 0):  # by its size: 64 bytes a particle, and a header
            raise TraceError(
                c.label,
                f"{c.topic}: a cloud of {about}{n} particles, over the cap max_particles = "
                f"{cap} ({c.cfg.origin})",
            )

    def fast(data: bytes, log_time: int, out: Collect) -> None:
        capped(len(data) // 64, "about ")  # before anything is decoded
        stamp, frame, arr = particle_array(data)
        capped(arr.shape[0])
        c.frame_ok(frame, c.cfg.map_frame, "header")
        out.rows[c.role].append((stamp, arr.shape[0]))
        out.cloud_arrays.append(arr)

    def lib(data: bytes, log_time: int, out: Collect) -> None:
        capped(len(data) // 64, "about ")
        m = c.des(data)
        capped(len(m.particles))
        c.frame_ok(m.header.frame_id, c.cfg.map_frame, "header")
        arr = np.array(
            [(*_xyz(p.pose.position), *_quat(p.pose.orientation), p.weight) for p in m.particles],
            dtype=np.float64,
        ).reshape(-1, 8)
        out.rows[c.role].append((_stamp(m.header), arr.shape[0]))
        out.cloud_arrays.append(arr)

    return fast if c.fast else lib


def _pose(c: _Ctx) -> Decoder:
    with_cov = c.role == "amcl_pose"

    def pose(data: bytes, log_time: int, out: Collect) -> None:
        if c.fast:
            cur = Cdr(data)
            stamp, frame = cur.header()
            p = cur.f8s(7)
            cov = cur.f8s(36) if with_cov else ()
        else:
            m = c.des(data)
            stamp, frame = _stamp(m.header), m.header.frame_id
            pp = m.pose.pose if with_cov else m.pose
            p = (*_xyz(pp.position), *_quat(pp.orientation))
            cov = tuple(float(v) for v in m.pose.covariance) if with_cov else ()
        c.frame_ok(frame, c.cfg.map_frame, "header")
        last: Any = cov if with_cov else -1  # a goal pose names no graph node
        out.rows[c.role].append((stamp, p[0], p[1], checked_yaw(*p[3:7]), last))

    return pose


def _odom(c: _Ctx) -> Decoder:
    # Odometry comes at 20 Hz with the same frame names: after one message is read field by
    # field, those that have its length and frame bytes are unpacked at its offsets
    same: list[
        Any
    ] = []  # [length, the frames bytes slice (after the stamp), frames, pose and twist offsets]

    def odom(data: bytes, log_time: int, out: Collect) -> None:
        if c.fast and same and len(data) == same[0] and data[same[1]] == same[2]:
            sec, nsec = I2.unpack_from(data, 4)
            p = D7.unpack_from(data, same[3])
            vx = D1.unpack_from(data, same[4])[0]
            out.rows[c.role].append(
                (sec * 1_000_000_000 + nsec, p[0], p[1], checked_yaw(*p[3:7]), vx)
            )
            return
        if c.fast:
            cur = Cdr(data)
            stamp, frame = cur.header()
            child = cur.string()
            cur.align(8)
            at_pose = cur.pos
            p = cur.f8s(7)
            cur.f8s(36)
            cur.align(8)
            at_twist = cur.pos
            tw = cur.f8s(6)
            if cur.e == "<" and not same:
                same.extend([len(data), slice(12, at_pose), data[12:at_pose], at_pose, at_twist])
        else:
            m = c.des(data)
            stamp, frame, child = _stamp(m.header), m.header.frame_id, m.child_frame_id
            pp = m.pose.pose
            p = (*_xyz(pp.position), *_quat(pp.orientation))
            tw = (*_xyz(m.twist.twist.linear), *_xyz(m.twist.twist.angular))
        c.frame_ok(frame, c.cfg.odom_frame, "header")
        if child not in c.cfg.base_frames:
            raise TraceError(
                c.label, f"{c.topic}: child frame {child!r}, expected one of {c.cfg.base_frames}"
            )
        out.rows[c.role].append((stamp, p[0], p[1], checked_yaw(*p[3:7]), tw[0]))

    return odom


def _tf(c: _Ctx) -> Decoder:
    odom_frame, base = c.cfg.odom_frame, c.cfg.base_frames

    def tf(data: bytes, log_time: int, out: Collect) -> None:
        # only odom -> base transforms are used (odometry where /odom is not recorded)
        if c.fast:
            cur = Cdr(data)
            for _ in range(cur.u32()):
                stamp, parent = cur.header()
                child = cur.string()
                t = cur.f8s(7)
                if parent == odom_frame and child in base:
                    out.rows[c.role].append((stamp, t[0], t[1], checked_yaw(*t[3:7]), 0.0))
            return
        m = c.des(data)
        for tr in m.transforms:
            if tr.header.frame_id == odom_frame and tr.child_frame_id in base:
                q = _quat(tr.transform.rotation)
                x, y, _ = _xyz(tr.transform.translation)
                out.rows[c.role].append((_stamp(tr.header), x, y, checked_yaw(*q), 0.0))

    return tf


def _cmd(c: _Ctx) -> Decoder:
    stamped = c.msgtype.endswith("TwistStamped")

    def cmd(data: bytes, log_time: int, out: Collect) -> None:
        stamp = log_time
        if c.fast:
            cur = Cdr(data)
            if stamped:
                stamp, _ = cur.header()
            tw = cur.f8s(6)
        else:
            m = c.des(data)
            t = m.twist if stamped else m
            if stamped:
                stamp = _stamp(m.header)
            tw = (*_xyz(t.linear), *_xyz(t.angular))
        out.rows[c.role].append((stamp, tw[0], tw[5]))

    return cmd


def _action_goal(c: _Ctx) -> Decoder:
    by_node = c.role == "route_goal"

    def action_goal(data: bytes, log_time: int, out: Collect) -> None:
        # one row per event: (stamp, x, y, yaw, graph node or -1, request key, kind);
        # requests and responses pair up by client and sequence number (the request's
        # UUID is not in the response); events logged without contents carry no goal
        m = c.des(data)
        info = m.info
        key = (bytes(info.client_gid), int(info.sequence_number))
        stamp = _stamp(info) or log_time
        if int(info.event_type) in REQUEST_EVENTS:
            for req in m.request:
                g = req.goal
                node = -1
                if by_node and not g.use_poses:
                    node, x, y, yaw = int(g.goal_id), math.nan, math.nan, math.nan
                else:
                    ps = g.goal if by_node else g.pose
                    c.frame_ok(ps.header.frame_id, c.cfg.map_frame, "goal pose")
                    x, y, _ = _xyz(ps.pose.position)
                    yaw = checked_yaw(*_quat(ps.pose.orientation))
                out.rows[c.role].append((stamp, x, y, yaw, node, key, True))
        else:
            for res in m.response:
                if not res.accepted:
                    out.rows[c.role].append((stamp, 0.0, 0.0, 0.0, -1, key, False))

    return action_goal


def _truth(c: _Ctx) -> Decoder:
    def truth(data: bytes, log_time: int, out: Collect) -> None:
        m = c.des(data)
        out.rows[c.role].append(
            (_stamp(m.header), int(m.state), int(m.cell), int(m.heading), float(m.slowdown))
        )

    return truth


_BUILDERS: dict[str, Callable[[_Ctx], Decoder]] = {
    "particle_cloud": _cloud,
    "amcl_pose": _pose,
    "goal": _pose,
    "odom": _odom,
    "tf": _tf,
    "cmd_vel": _cmd,
    "navigate_to_pose": _action_goal,
    "route_goal": _action_goal,
    "truth": _truth,
}


def _stamp(h: Any) -> int:
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


def _xyz(v: Any) -> tuple[float, float, float]:
    return float(v.x), float(v.y), float(v.z)


def _quat(q: Any) -> tuple[float, float, float, float]:
    return float(q.x), float(q.y), float(q.z), float(q.w)
