"""Message types of a bag: the reference store (Jazzy and the nav2_msgs types no core store
holds), a bag's own ``ros2msg`` schema records parsed once per set, and their layouts (equal
layouts have equal CDR, so this reader's direct decoding applies)."""

from __future__ import annotations

from functools import cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipeline.core.errors import TraceError

PARTICLE = "nav2_msgs/msg/Particle"
PARTICLE_CLOUD = "nav2_msgs/msg/ParticleCloud"
TRUE_POSE = "sitcost_msgs/msg/TruePose"
# Action goals as recorded by service introspection (Jazzy and later: `ros2 bag record` of an
# action's hidden `<action>/_action/send_goal/_service_event` topic, or `--action` on Kilted):
# one event per goal request sent or received and per response, under the `<T>_SendGoal_Event`
# type the rosidl generator derives from the .action file.
NAVIGATE_EVENT = "nav2_msgs/action/NavigateToPose_SendGoal_Event"
ROUTE_EVENT = "nav2_msgs/action/ComputeAndTrackRoute_SendGoal_Event"
COMPUTE_ROUTE_EVENT = "nav2_msgs/action/ComputeRoute_SendGoal_Event"
_ROUTE_GOAL = (
    "uint16 start_id\ngeometry_msgs/PoseStamped start\nuint16 goal_id\n"
    "geometry_msgs/PoseStamped goal\nbool use_start\nbool use_poses\n"
)
# Definitions of the types that no ROS 2 distribution's core store holds (nav2_msgs' action
# goals as the rosidl generator expands them; a bag's own schema records are what is parsed).
EXTRA_MSGS: dict[str, str] = {
    PARTICLE: "geometry_msgs/Pose pose\nfloat64 weight\n",
    PARTICLE_CLOUD: "std_msgs/Header header\nnav2_msgs/Particle[] particles\n",
    TRUE_POSE: (
        "# the simulator's ground truth at an AMCL update (not a Nav2 topic)\n"
        "std_msgs/Header header\nint32 state\nint32 cell\nint32 heading\nfloat64 slowdown\n"
        "geometry_msgs/Pose pose\n"
    ),
    **{
        f"nav2_msgs/action/{name}_{part}": text
        for name, goal in (
            ("NavigateToPose", "geometry_msgs/PoseStamped pose\nstring behavior_tree\n"),
            ("ComputeAndTrackRoute", _ROUTE_GOAL),
            ("ComputeRoute", _ROUTE_GOAL),
        )
        for part, text in (
            ("Goal", goal),
            ("SendGoal_Request", f"unique_identifier_msgs/UUID goal_id\n{name}_Goal goal\n"),
            ("SendGoal_Response", "bool accepted\nbuiltin_interfaces/Time stamp\n"),
            (
                "SendGoal_Event",
                f"service_msgs/ServiceEventInfo info\n{name}_SendGoal_Request[<=1] request\n"
                f"{name}_SendGoal_Response[<=1] response\n",
            ),
        )
    },
}


def _reference_store() -> Typestore:
    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in EXTRA_MSGS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


REFERENCE = _reference_store()
MSGDEF_SEP = "=" * 80 + "\n"


def msgdef_text(ts: Typestore, name: str) -> str:
    """A type's ros2msg schema text as rosbag2 writes it: its definition, then every nested
    type's after a ``MSG:`` line (rosbags' own generator knows no action types)."""

    def own(n: str) -> str:
        return EXTRA_MSGS.get(n) or ts.generate_msgdef(n, ros_version=2)[0].split(MSGDEF_SEP)[0]

    seen: list[str] = []

    def walk(n: str) -> None:
        for _, (_, field_spec) in ts.fielddefs[n][1]:
            spec: Any = field_spec
            while isinstance(spec, tuple):  # arrays and sequences: (element, size)
                spec = spec[0] if not isinstance(spec[0], int) else spec[1]
            if isinstance(spec, str) and spec in ts.fielddefs and spec not in seen:
                seen.append(spec)
                walk(spec)

    walk(name)
    return own(name) + "".join(f"\n{MSGDEF_SEP}MSG: {d}\n{own(d)}" for d in seen)


def _layout(ts: Typestore, name: str, seen: tuple[str, ...] = ()) -> tuple[Any, ...]:
    """A type's fields, nested types expanded: equal layouts have equal CDR."""
    if name in seen or name not in ts.fielddefs:
        return (name,)
    _, fields = ts.fielddefs[name]
    out = []
    for fname, (kind, spec) in fields:
        out.append((fname, int(kind), _spec(ts, spec, (*seen, name))))
    return tuple(out)


def _spec(ts: Typestore, spec: Any, seen: tuple[str, ...]) -> Any:
    if isinstance(spec, str):
        return _layout(ts, spec, seen)
    if isinstance(spec, tuple):
        return tuple(_spec(ts, s, seen) for s in spec)
    return spec if not hasattr(spec, "value") else spec.value


@cache
def _reference_layout(name: str) -> tuple[Any, ...]:
    return _layout(REFERENCE, name)


_STORES: dict[tuple[tuple[str, str], ...], Typestore] = {}


def bag_typestore(schemas: dict[str, str], label: str) -> Typestore:
    """A typestore of the bag's own ``ros2msg`` schema records (type name -> definition text);
    parsed once per process per set of definitions (a robot's bags all carry the same)."""
    key = tuple(sorted(schemas.items()))
    if key not in _STORES:
        _STORES[key] = _parse_store(schemas, label)
    return _STORES[key]


def _parse_store(schemas: dict[str, str], label: str) -> Typestore:
    ts = get_typestore(Stores.EMPTY)
    for name, text in sorted(schemas.items()):
        try:
            ts.register(get_types_from_msg(text, name))
        except Exception as exc:  # the parser's own errors: a definition it cannot read
            why = " ".join(str(exc).split())
            raise TraceError(label, f"schema of {name} cannot be parsed ({why})") from exc
    return ts


def channel_store(name: str, defs: dict[str, str], label: str, action: bool) -> Typestore:
    """The typestore of a channel's type: its schema record's. rosbag2 (to 2026 at least)
    records an introspection event topic (``action``) under the raw .srv / .action text, or no
    definition, instead of the event message's: an action goal's type is then this reader's
    definition (the rosidl expansion of nav2_msgs' .action file)."""
    if action:
        text = defs.get(name, "")
        if "---" in (line.strip() for line in text.splitlines()):
            return REFERENCE  # a .srv or .action file's text, not a message definition
        try:
            store = bag_typestore({name: defs[name]}, label)
            if name in store.fielddefs:
                return store
        except (KeyError, TraceError):
            pass
        return REFERENCE
    return bag_typestore({name: defs[name]}, label)


def is_reference_layout(store: Typestore, name: str) -> bool:
    """The type has the layout this reader decodes directly (the reference store's)."""
    return _layout(store, name) == _reference_layout(name)


def has_particles(store: Typestore) -> bool:
    return PARTICLE in store.fielddefs
