"""ROS 2 bags as execution traces: the reader of rosbag2 folders and bare ROS 2 MCAP files.

A bag is a rosbag2 folder (``metadata.yaml`` + ``.mcap`` files) or one MCAP file of profile
``ros2`` with ``cdr`` messages under ``ros2msg`` schemas; the topics are named by the config
(config.py). Goals come from NavigateToPose or nav2_route action goals (their send_goal service
introspection events) where recorded, else from ``/goal_pose``. A truncated or corrupt bag
yields its readable prefix with the reason it stopped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.records import Channel, Header, Metadata, Schema

from pipeline.core.errors import TraceError
from pipeline.formats._mcap import Progress, describe_fault, records
from pipeline.formats.rosbag.cdr import yaw_of
from pipeline.formats.rosbag.config import ACTION_ROLES, GOAL_ROLES, ROLE_TYPES, BagConfig
from pipeline.formats.rosbag.decoders import Collect, Decoder, channel_decoder
from pipeline.formats.rosbag.discovery import PROFILE, bag_files
from pipeline.formats.rosbag.typestore import channel_store

# Stamps before 2001-09-09 (1e9 s) are not UTC: a bag recorded in simulated time.
MIN_UTC_NS = 1_000_000_000 * 1_000_000_000


@dataclass
class Series:
    """Timed samples of one role: ``stamp`` (n,) int64 UTC ns (header stamps) and columns."""

    stamp: np.ndarray
    cols: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp.size)


@dataclass
class Clouds:
    """Particle clouds: per message ``stamp`` (n,) and ``offsets`` (n + 1,) into the particle
    arrays ``x``, ``y``, ``yaw`` (rad) and ``weight``, each (m,) float64."""

    stamp: np.ndarray
    offsets: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp.size)


@dataclass
class BagContents:
    """Everything ingest uses from one bag."""

    path: Path
    label: str
    topics: dict[str, str]  # every topic of the bag -> its type
    custom: dict[str, str]  # rosbag2 custom_data (the simulator names its world there)
    clouds: Clouds | None
    amcl: Series | None  # x, y, yaw, cov (n, 36)
    odom: Series | None  # x, y, yaw, vx (from /odom, else /tf odom -> base)
    cmd_vel: Series | None  # vx, wz (log times where the message has no header)
    goals: Series | None  # x, y, yaw, node (a route goal's graph node id; else -1, x/y the pose)
    truth: Series | None  # state, cell, heading, slowdown
    messages: int  # messages decoded
    partial: str | None = None


def read_bag(path: Path, cfg: BagConfig, *, label: str | None = None) -> BagContents:
    """Read one bag's Nav2 topics (see the module docstring).

    Raises TraceError naming the bag and the fault: not a bag, foreign encoding, needed topics
    missing, a needed topic of an unknown type, wrong frames, undecodable messages. A bag that
    breaks off (truncated file, corrupt chunk) gives what was read before, with ``partial``.
    """
    path = Path(path)
    name = label or str(path)
    files = bag_files(path)
    want = {topic: role for role, topic in cfg.topics.items()}
    schemas: dict[int, Schema] = {}
    channel_role: dict[int, tuple[str, Decoder] | None] = {}
    topics: dict[str, str] = {}
    custom: dict[str, str] = {}
    defs: dict[str, str] = {}
    out = Collect()
    n_msgs = 0
    partial: str | None = None
    seen_any = False
    for f in files:
        shown = name if f == path else f"{name}/{f.name}"
        try:
            stream = open(f, "rb")  # noqa: SIM115
        except OSError as exc:
            raise TraceError(shown, f"cannot open ({exc.strerror})") from exc
        progress = Progress()
        with stream:
            try:
                for rec in records(stream, progress=progress):
                    seen_any = True
                    if isinstance(rec, tuple):
                        ch, log_time, data = rec
                        if ch not in channel_role:
                            raise TraceError(shown, f"message on undeclared channel {ch}")
                        handler = channel_role[ch]
                        if handler is None:
                            continue
                        try:
                            handler[1](data, log_time, out)
                        except (ValueError, struct.error, UnicodeDecodeError, IndexError) as exc:
                            raise TraceError(
                                shown,
                                f"undecodable {topics[cfg.topics[handler[0]]]} message on "
                                f"{cfg.topics[handler[0]]} ({exc})",
                            ) from exc
                        n_msgs += 1
                    elif isinstance(rec, Header):
                        if rec.profile != PROFILE:
                            raise TraceError(
                                shown, f"not a ROS 2 bag (MCAP profile {rec.profile!r})"
                            )
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                        if rec.encoding == "ros2msg":
                            defs[rec.name] = rec.data.decode()
                    elif isinstance(rec, Channel):
                        topics[rec.topic] = (
                            schemas[rec.schema_id].name if rec.schema_id in (schemas) else ""
                        )
                        role = want.get(rec.topic)
                        if role is None:
                            channel_role[rec.id] = None
                            continue
                        _check_channel(rec, role, schemas, shown)
                        # the channel's own type, parsed from its schema record
                        name_ = topics[rec.topic]
                        store = channel_store(name_, defs, shown, role in ACTION_ROLES)
                        channel_role[rec.id] = (
                            role,
                            channel_decoder(rec, role, schemas, store, cfg, shown),
                        )
                    elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                        custom.update(_custom_data(rec.metadata.get("serialized_metadata", "")))
            except TraceError:
                raise
            except Exception as exc:  # the record reader's failures: a corrupt or cut file
                fault = describe_fault(exc)
                if progress.data_end:
                    continue  # damage after the data section (summary, indexes) loses nothing
                if not (seen_any and n_msgs):
                    raise TraceError(shown, fault) from exc
                partial = f"{f.name}: {fault}"
        if partial is not None:
            break  # a broken file ends the bag: the later files would leave a hole
    if not seen_any:
        raise TraceError(name, "empty file")
    if not out.rows["odom"]:
        for data, log_time, fn in out.tf_raw:
            try:
                fn(data, log_time, out)
            except (ValueError, struct.error, UnicodeDecodeError, IndexError) as exc:
                raise TraceError(
                    name, f"undecodable message on {cfg.topics['tf']} ({exc})"
                ) from exc
    _check_topics(name, topics, cfg)
    return _contents(path, name, topics, custom, out, n_msgs, partial)


def _check_channel(ch: Channel, role: str, schemas: dict[int, Schema], label: str) -> None:
    """A needed topic must carry CDR of one of its role's types under a ros2msg schema."""
    sch = schemas.get(ch.schema_id)
    got = "none" if sch is None else sch.name
    if ch.message_encoding != "cdr":
        raise TraceError(
            label, f"topic {ch.topic} has message encoding {ch.message_encoding!r}, expected 'cdr'"
        )
    if sch is None or sch.name not in ROLE_TYPES[role]:
        raise TraceError(
            label,
            f"topic {ch.topic} has type {got!r}, expected {' or '.join(ROLE_TYPES[role])}",
        )
    if sch.encoding != "ros2msg" and role not in ACTION_ROLES:
        raise TraceError(label, f"topic {ch.topic}: schema encoding {sch.encoding!r}, not ros2msg")


def _custom_data(text: str) -> dict[str, str]:
    try:
        info = yaml.safe_load(text) or {}
        data = info.get("custom_data") or {}
        return {str(k): str(v) for k, v in data.items()}
    except (yaml.YAMLError, AttributeError):
        return {}


def needed(cfg: BagConfig) -> list[tuple[str, ...]]:
    """The roles a bag must have, as alternatives: one of each tuple."""
    return [("particle_cloud", "amcl_pose"), ("odom", "tf")]


def _check_topics(name: str, topics: dict[str, str], cfg: BagConfig) -> None:
    lacking = [
        " or ".join(cfg.topics[r] for r in alt)
        for alt in needed(cfg)
        if not any(cfg.topics.get(r) in topics for r in alt)
    ]
    if lacking:
        have = ", ".join(sorted(topics)) or "none"
        raise TraceError(
            name,
            f"not a Nav2 execution log: lacks {'; '.join(lacking)} (topics: {have})",
        )


def _contents(
    path: Path,
    name: str,
    topics: dict[str, str],
    custom: dict[str, str],
    out: Collect,
    n_msgs: int,
    partial: str | None,
) -> BagContents:
    def series(role: str, cols: tuple[str, ...]) -> Series | None:
        rows = out.rows[role]
        if not rows:
            return None
        order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")
        stamp = np.array([r[0] for r in rows], dtype=np.int64)[order]
        s = Series(stamp)
        for j, c in enumerate(cols, start=1):
            if c == "cov":
                s.cols[c] = np.array([r[j] for r in rows], dtype=np.float64).reshape(-1, 36)[order]
            else:
                s.cols[c] = np.array([r[j] for r in rows], dtype=np.float64)[order]
        return s

    clouds = None
    if out.rows["particle_cloud"]:
        counts = np.array([r[1] for r in out.rows["particle_cloud"]], dtype=np.int64)
        arr = np.concatenate(out.cloud_arrays) if out.cloud_arrays else np.zeros((0, 8))
        offsets = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        clouds = Clouds(
            stamp=np.array([r[0] for r in out.rows["particle_cloud"]], dtype=np.int64),
            offsets=offsets,
            x=np.ascontiguousarray(arr[:, 0]),
            y=np.ascontiguousarray(arr[:, 1]),
            yaw=yaw_of(arr[:, 3], arr[:, 4], arr[:, 5], arr[:, 6]),
            weight=np.ascontiguousarray(arr[:, 7]),
        )
    odom = series("odom", ("x", "y", "yaw", "vx"))
    if odom is None:
        odom = series("tf", ("x", "y", "yaw", "vx"))
    goals = None
    for role in GOAL_ROLES:
        if role != "goal":
            out.rows[role] = _accepted_goals(out.rows[role])
        goals = series(role, ("x", "y", "yaw", "node"))
        if goals is not None:
            break
    return BagContents(
        path=path,
        label=name,
        topics=topics,
        custom=custom,
        clouds=clouds,
        amcl=series("amcl_pose", ("x", "y", "yaw", "cov")),
        odom=odom,
        cmd_vel=series("cmd_vel", ("vx", "wz")),
        goals=goals,
        truth=series("truth", ("state", "cell", "heading", "slowdown")),
        messages=n_msgs,
        partial=partial,
    )


def _accepted_goals(rows: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """Action goal events -> one row per goal request (its first event: the client's and the
    server's events of one request are the same goal), less the requests the server refused."""
    refused = {r[5] for r in rows if not r[6]}
    first: dict[Any, tuple[Any, ...]] = {}
    for r in sorted((r for r in rows if r[6]), key=lambda r: r[0]):
        first.setdefault(r[5], r)
    return [r for k, r in first.items() if k not in refused]
