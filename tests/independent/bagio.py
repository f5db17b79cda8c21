"""Messages and rosbag2 folders, through rosbags only.

Every message type is serialized by rosbags' typestore (``serialize_cdr``, which checks the
message against its .msg definition). Messages of one topic have one fixed layout (same frame
names, fixed particle count), so a topic's messages are rows of one byte template: the
template is serialized once with a distinct sentinel in every varying field, the sentinels'
offsets are found in its bytes, and the rows get the real values by NumPy. Rows are checked
against ``serialize_cdr`` of the same message built field by field (``Template.check``).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

S = 1_000_000_000
# nav2_msgs as Kilted defines them (no ROS distribution's core store holds them)
NAV2_MSGS = {
    "nav2_msgs/msg/Particle": "geometry_msgs/Pose pose\nfloat64 weight\n",
    "nav2_msgs/msg/ParticleCloud": "std_msgs/Header header\nnav2_msgs/Particle[] particles\n",
    "nav2_msgs/msg/RouteNode": "uint16 nodeid\ngeometry_msgs/Point position\n",
    "nav2_msgs/msg/RouteEdge": "uint16 edgeid\ngeometry_msgs/Point start\ngeometry_msgs/Point end\n",
    "nav2_msgs/msg/Route": (
        "std_msgs/Header header\nfloat32 route_cost\nRouteNode[] nodes\nuint16[] edge_ids\n"
    ),
    "nav2_msgs/action/ComputeAndTrackRoute_Feedback": (
        "uint16 last_node_id\nuint16 next_node_id\nuint16 current_edge_id\n"
        "nav2_msgs/Route route\nnav_msgs/Path path\nstring[] operations_triggered\n"
        "bool rerouted\n"
    ),
    "nav2_msgs/action/ComputeAndTrackRoute_FeedbackMessage": (
        "unique_identifier_msgs/UUID goal_id\nComputeAndTrackRoute_Feedback feedback\n"
    ),
}


def typestore() -> Typestore:
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in NAV2_MSGS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


SEP = "=" * 80 + "\n"


def msgdef(ts: Typestore, typename: str) -> str:
    """The ros2msg schema text of a type as rosbag2 writes it: its definition, then each
    nested type's after a ``MSG:`` line (rosbags generates it for message types, not for the
    types of an action)."""
    if "/msg/" in typename and not any("/action/" in d for d in _nested(ts, typename)):
        return str(ts.generate_msgdef(typename, ros_version=2)[0])

    def own(name: str) -> str:
        if name in NAV2_MSGS:
            return NAV2_MSGS[name]
        return str(ts.generate_msgdef(name, ros_version=2)[0]).split(SEP)[0]

    def label(name: str) -> str:
        return name.replace("/msg/", "/")

    return own(typename) + "".join(f"{SEP}MSG: {label(d)}\n{own(d)}" for d in _nested(ts, typename))


def _nested(ts: Typestore, typename: str) -> list[str]:
    """Every type nested in ``typename``, depth first, each once."""
    seen: list[str] = []

    def walk(name: str) -> None:
        for _, (_, field_spec) in ts.fielddefs[name][1]:
            spec: Any = field_spec
            while isinstance(spec, tuple):  # arrays and sequences: ((kind, element), size)
                spec = spec[1] if spec and not isinstance(spec[0], tuple) else spec[0]
            if isinstance(spec, str) and spec in ts.fielddefs and spec not in seen:
                seen.append(spec)
                walk(spec)

    walk(typename)
    return seen


Slot = Callable[[str, str], Any]  # (field name, kind 'f8'|'i4'|'u4') -> value


@dataclass
class Template:
    """One topic's fixed message layout: ``make(slot)`` builds the message, taking each
    varying field's value from ``slot(name, kind)``."""

    ts: Typestore
    typename: str
    make: Callable[[Slot], Any]
    blob: np.ndarray = field(init=False)
    offsets: dict[str, tuple[int, str]] = field(init=False)

    def __post_init__(self) -> None:
        kinds: dict[str, str] = {}
        sentinels: dict[str, Any] = {}

        def slot(name: str, kind: str) -> Any:
            if name not in sentinels:
                j = len(sentinels) + 1
                kinds[name] = kind
                sentinels[name] = (
                    float(np.float64(1.0e200) * (1.0 + j * 1.0e-6))
                    if kind == "f8"
                    else 0x5A5A0000 + j
                )
            return sentinels[name]

        raw = bytes(self.ts.serialize_cdr(self.make(slot), self.typename))
        self.blob = np.frombuffer(raw, dtype=np.uint8).copy()
        self.offsets = {}
        for name, value in sentinels.items():
            kind = kinds[name]
            pattern = struct.pack("<d" if kind == "f8" else "<I", value)
            at = raw.find(pattern)
            if at < 0 or raw.find(pattern, at + 1) >= 0:
                raise ValueError(f"{self.typename}: field {name} not placed once in the template")
            self.offsets[name] = (at, kind)

    def rows(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """(N, len) uint8: row k is the message whose fields are ``values[name][k]``."""
        n = len(next(iter(values.values())))
        out = np.repeat(self.blob[None, :], n, axis=0)
        for name, (at, kind) in self.offsets.items():
            dt = np.dtype("<f8") if kind == "f8" else np.dtype("<u4")
            col = np.asarray(values[name]).astype(dt)
            out[:, at : at + dt.itemsize] = col.view(np.uint8).reshape(n, dt.itemsize)
        return out

    def message(self, values: dict[str, np.ndarray], k: int) -> Any:
        def slot(name: str, kind: str) -> Any:
            v = values[name][k]
            return float(v) if kind == "f8" else int(v)

        return self.make(slot)

    def check(self, values: dict[str, np.ndarray], rows: np.ndarray, ks: Iterable[int]) -> None:
        """Each row k in ``ks`` equals ``serialize_cdr`` of the message built field by field."""
        for k in ks:
            ref = bytes(self.ts.serialize_cdr(self.message(values, k), self.typename))
            if ref != rows[k].tobytes():
                raise AssertionError(f"{self.typename}: row {k} differs from serialize_cdr")


@dataclass
class Topic:
    name: str
    typename: str
    stamps: np.ndarray  # int64 UTC ns, the log time of each message
    rows: list[bytes] | np.ndarray  # serialized messages


def write_bag(ts: Typestore, folder: Path, topics: list[Topic]) -> None:
    """A rosbag2 folder (metadata.yaml + one MCAP file), messages in log-time order."""
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = [
            w.add_connection(
                t.name, t.typename, msgdef=msgdef(ts, t.typename), rihs01=ts.hash_rihs01(t.typename)
            )
            for t in topics
        ]
        stamps = np.concatenate([np.asarray(t.stamps, dtype=np.int64) for t in topics])
        which = np.concatenate([np.full(len(t.stamps), i) for i, t in enumerate(topics)])
        index = np.concatenate([np.arange(len(t.stamps)) for t in topics])
        order = np.lexsort((index, which, stamps))
        for j in order:
            t = topics[which[j]]
            data = t.rows[index[j]]
            w.write(
                conns[which[j]], int(stamps[j]), data if isinstance(data, bytes) else data.tobytes()
            )


# --- message builders (field values from a slot) ------------------------------------------


def header(ts: Typestore, slot: Slot, prefix: str, frame: str) -> Any:
    T = ts.types
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](
            sec=slot(f"{prefix}sec", "u4"), nanosec=slot(f"{prefix}nsec", "u4")
        ),
        frame_id=frame,
    )


def pose(ts: Typestore, slot: Slot, p: str) -> Any:
    T = ts.types
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=slot(f"{p}x", "f8"), y=slot(f"{p}y", "f8"), z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=slot(f"{p}qz", "f8"), w=slot(f"{p}qw", "f8")
        ),
    )


def stamp_values(t_ns: np.ndarray, prefix: str = "") -> dict[str, np.ndarray]:
    t = np.asarray(t_ns, dtype=np.int64)
    return {f"{prefix}sec": t // S, f"{prefix}nsec": t % S}


def pose_values(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, p: str) -> dict[str, np.ndarray]:
    return {f"{p}x": x, f"{p}y": y, f"{p}qz": np.sin(yaw / 2), f"{p}qw": np.cos(yaw / 2)}
