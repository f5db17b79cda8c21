"""The topic mapping of a site's bags (``datasets/rosbag.yaml``, overridden by a dataset's own
``<data>/rosbag.yaml``): which topic plays which role, the frames, and what the bag does not say."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.core import paths
from pipeline.core.errors import TraceError, YamlError
from pipeline.core.yamlsafe import read_yaml
from pipeline.formats.rosbag.typestore import (
    COMPUTE_ROUTE_EVENT,
    NAVIGATE_EVENT,
    PARTICLE_CLOUD,
    ROUTE_EVENT,
    TRUE_POSE,
)

DEFAULT_CONFIG = paths.REPO / "datasets" / "rosbag.yaml"
CONFIG_NAME = "rosbag.yaml"  # a dataset's own mapping, beside its raw/ folder

# Types this reader needs per role; the truth role is the simulator's and optional.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "particle_cloud": (PARTICLE_CLOUD,),
    "amcl_pose": ("geometry_msgs/msg/PoseWithCovarianceStamped",),
    "odom": ("nav_msgs/msg/Odometry",),
    "cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "goal": ("geometry_msgs/msg/PoseStamped",),
    "navigate_to_pose": (NAVIGATE_EVENT,),
    "route_goal": (ROUTE_EVENT, COMPUTE_ROUTE_EVENT),
    "truth": (TRUE_POSE,),
}
# Where a bag has several goal roles, the first present gives the legs: the navigator's own
# goals (a /goal_pose from RViz becomes a NavigateToPose goal, and a route-following
# navigator sends a ComputeAndTrackRoute goal for it: the same leg two or three times).
GOAL_ROLES = ("navigate_to_pose", "route_goal", "goal")
# nav2_route's goal (Kilted): graph node ids, or poses where use_poses is set
ACTION_ROLES = ("navigate_to_pose", "route_goal")
# what the Viterbi stage may take as evidence for a bag's steps (stages/viterbi.py)
EVIDENCE_MODES = ("belief", "hard", "tempered", "flat")
ACTION_MODELS = ("cells", "soft")  # how odometry becomes actions (stages/ingest/bag.py)


# Caps on what one bag may make ingest hold (a 16 MiB chunk limit alone lets many chunks add
# up): the message bytes handed to decoders (ingest's peak is about 3-4 times these: the bytes,
# their columns, the binning into states) and the particles of one cloud (Nav2's AMCL keeps at
# most 2,000 by default).
MAX_BAG_BYTES = 128 * 1024 * 1024
MAX_PARTICLES = 50_000
MAX_SPEED_M_S = 10.0  # a velocity command faster than this is a corrupt value, not a robot


@dataclass(frozen=True)
class BagConfig:
    """The topic mapping and frames of a site's bags, what the bag does not say, and the caps."""

    topics: dict[str, str]  # role -> topic name (roles: ROLE_TYPES)
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frames: tuple[str, ...] = ("base_link", "base_footprint")
    world: str | None = None  # a world name or path, when the bags do not name theirs
    nominal_speed_m_s: float | None = None  # the controller's max; default: from cmd_vel
    max_gap_s: float = 30.0  # a longer silence of the odometry is a clock jump
    actions: str = "soft"  # how odometry becomes actions (stages/ingest/bag.py: ACTION_MODELS)
    evidence: str = "belief"  # what the Viterbi stage takes as evidence (viterbi.EVIDENCE_MODES)
    max_bag_bytes: int = MAX_BAG_BYTES  # message bytes decoded per bag
    max_particles: int = MAX_PARTICLES  # particles per cloud
    max_speed_m_s: float = MAX_SPEED_M_S  # velocity commands beyond are dropped
    origin: str = str(DEFAULT_CONFIG)

    def __post_init__(self) -> None:
        if self.actions not in ACTION_MODELS:
            raise TraceError(self.origin, f"actions {self.actions!r} not one of {ACTION_MODELS}")
        if self.evidence not in EVIDENCE_MODES:
            raise TraceError(self.origin, f"evidence {self.evidence!r} not one of {EVIDENCE_MODES}")
        for key in ("nominal_speed_m_s", "max_gap_s", "max_speed_m_s"):
            v = getattr(self, key)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise TraceError(self.origin, f"{key} is {v!r}, not a positive finite number")
        for key in ("max_bag_bytes", "max_particles"):
            if getattr(self, key) < 1:
                raise TraceError(self.origin, f"{key} is {getattr(self, key)!r}, not >= 1")


def load_config(dataset_root: Path | None = None) -> BagConfig:
    """The defaults of ``datasets/rosbag.yaml``, overridden by ``<dataset_root>/rosbag.yaml``;
    TraceError naming the file on any fault of either."""
    raw = _yaml(DEFAULT_CONFIG)
    origin = str(DEFAULT_CONFIG)
    own = None if dataset_root is None else Path(dataset_root) / CONFIG_NAME
    if own is not None and own.is_file():
        over = _yaml(own)
        topics = {**_mapping(raw, "topics", origin), **_mapping(over, "topics", str(own))}
        raw = {**raw, **over, "topics": topics}
        origin = str(own)
    return parse_config(raw, origin)


def config_key(dataset_root: Path) -> str:
    """What of a dataset's own config ingest depends on: 16 hex digits of its rosbag.yaml bytes
    ("" when it has none; the defaults' file is in the ingest stage's code key)."""
    own = Path(dataset_root) / CONFIG_NAME
    try:
        data = own.read_bytes()
    except OSError:
        return ""
    return hashlib.sha256(data).hexdigest()[:16]


_KNOWN = {
    "topics",
    "frames",
    "world",
    "nominal_speed_m_s",
    "max_gap_s",
    "actions",
    "evidence",
    "max_bag_bytes",
    "max_particles",
    "max_speed_m_s",
}


def parse_config(raw: dict[str, Any], origin: str) -> BagConfig:
    """A BagConfig from a parsed mapping; TraceError naming ``origin`` on bad keys or values."""
    unknown = sorted(str(k) for k in set(raw) - _KNOWN)
    if unknown:
        raise TraceError(origin, f"unknown keys {unknown} (known: {sorted(_KNOWN)})")
    topics = {
        _text(k, "topics", origin): _text(v, f"topics.{k}", origin)
        for k, v in _mapping(raw, "topics", origin).items()
    }
    bad = sorted(set(topics) - set(ROLE_TYPES))
    if bad:
        raise TraceError(origin, f"unknown topic roles {bad} (known: {sorted(ROLE_TYPES)})")
    frames = _mapping(raw, "frames", origin)
    base = frames.get("base", ["base_link", "base_footprint"])
    world = raw.get("world")
    return BagConfig(
        topics=topics,
        map_frame=_text(frames.get("map", "map"), "frames.map", origin),
        odom_frame=_text(frames.get("odom", "odom"), "frames.odom", origin),
        base_frames=tuple(
            _text(b, "frames.base", origin) for b in (base if isinstance(base, list) else [base])
        ),
        world=None if world is None else _text(world, "world", origin),
        nominal_speed_m_s=_number(raw, "nominal_speed_m_s", None, origin),
        max_gap_s=_number(raw, "max_gap_s", 30.0, origin),
        actions=_text(raw.get("actions", "soft"), "actions", origin),
        evidence=_text(raw.get("evidence", "belief"), "evidence", origin),
        max_bag_bytes=int(_number(raw, "max_bag_bytes", MAX_BAG_BYTES, origin)),
        max_particles=int(_number(raw, "max_particles", MAX_PARTICLES, origin)),
        max_speed_m_s=_number(raw, "max_speed_m_s", MAX_SPEED_M_S, origin),
        origin=origin,
    )


def _mapping(raw: dict[str, Any], key: str, origin: str) -> dict[Any, Any]:
    v = raw.get(key)
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise TraceError(origin, f"{key} must be a mapping, not a {_kind(v)}")
    return v


def _text(v: object, key: str, origin: str) -> str:
    if isinstance(v, str | int) and not isinstance(v, bool):
        return str(v)
    raise TraceError(origin, f"{key} must be a name, not a {_kind(v)}")


def _number(raw: dict[str, Any], key: str, default: Any, origin: str) -> Any:
    v = raw.get(key, default)
    if v is None or v is default:
        return v
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TraceError(origin, f"{key} must be a number, not a {_kind(v)}")
    f = float(v)
    if not (math.isfinite(f) and f > 0):
        raise TraceError(origin, f"{key} is {v!r}, not a positive finite number")
    return f


def _kind(v: object) -> str:
    names = {dict: "mapping", list: "list", str: "string", bool: "boolean", float: "number"}
    return "null" if v is None else "number" if type(v) is int else names.get(type(v), "value")


def _yaml(p: Path) -> dict[str, Any]:
    try:
        raw = read_yaml(p)
    except YamlError as exc:
        raise TraceError(p, f"cannot read the bag topic mapping: {exc.fault}") from exc
    if not isinstance(raw, dict):
        raise TraceError(p, "the bag topic mapping must be a mapping")
    return raw
