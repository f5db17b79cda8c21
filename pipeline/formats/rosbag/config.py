"""The topic mapping of a site's bags (``datasets/rosbag.yaml``, overridden by a dataset's own
``<data>/rosbag.yaml``): which topic plays which role, the frames, and what the bag does not say."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from pipeline.core import paths
from pipeline.core.errors import TraceError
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
ACTION_MODELS = ("cells", "soft")  # how odometry becomes actions (stages/bag.py)


@dataclass(frozen=True)
class BagConfig:
    """The topic mapping and frames of a site's bags, and what the bag does not say."""

    topics: dict[str, str]  # role -> topic name (roles: ROLE_TYPES)
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frames: tuple[str, ...] = ("base_link", "base_footprint")
    world: str | None = None  # a world name or path, when the bags do not name theirs
    nominal_speed_m_s: float | None = None  # the controller's max; default: from cmd_vel
    max_gap_s: float = 30.0  # a longer silence of the odometry is a clock jump
    actions: str = "soft"  # how odometry becomes actions (stages/bag.py: ACTION_MODELS)
    evidence: str = "belief"  # what the Viterbi stage takes as evidence (viterbi.EVIDENCE_MODES)
    origin: str = str(DEFAULT_CONFIG)

    def __post_init__(self) -> None:
        if self.actions not in ACTION_MODELS:
            raise TraceError(self.origin, f"actions {self.actions!r} not one of {ACTION_MODELS}")
        if self.evidence not in EVIDENCE_MODES:
            raise TraceError(self.origin, f"evidence {self.evidence!r} not one of {EVIDENCE_MODES}")


def load_config(dataset_root: Path | None = None) -> BagConfig:
    """The defaults of ``datasets/rosbag.yaml``, overridden by ``<dataset_root>/rosbag.yaml``."""
    raw = _yaml(DEFAULT_CONFIG)
    origin = str(DEFAULT_CONFIG)
    own = None if dataset_root is None else Path(dataset_root) / CONFIG_NAME
    if own is not None and own.is_file():
        over = _yaml(own)
        topics = {**raw.get("topics", {}), **(over.get("topics") or {})}
        raw = {**raw, **over, "topics": topics}
        origin = str(own)
    return parse_config(raw, origin)


def parse_config(raw: dict[str, Any], origin: str) -> BagConfig:
    """A BagConfig from a parsed mapping; TraceError naming ``origin`` on bad keys."""
    known = {
        "topics",
        "frames",
        "world",
        "nominal_speed_m_s",
        "max_gap_s",
        "actions",
        "evidence",
    }
    unknown = sorted(set(raw) - known)
    if unknown:
        raise TraceError(origin, f"unknown keys {unknown} (known: {sorted(known)})")
    topics = {str(k): str(v) for k, v in (raw.get("topics") or {}).items()}
    bad = sorted(set(topics) - set(ROLE_TYPES))
    if bad:
        raise TraceError(origin, f"unknown topic roles {bad} (known: {sorted(ROLE_TYPES)})")
    frames = raw.get("frames") or {}
    base = frames.get("base", ["base_link", "base_footprint"])
    speed = raw.get("nominal_speed_m_s")
    return BagConfig(
        topics=topics,
        map_frame=str(frames.get("map", "map")),
        odom_frame=str(frames.get("odom", "odom")),
        base_frames=tuple(str(b) for b in (base if isinstance(base, list) else [base])),
        world=None if raw.get("world") is None else str(raw["world"]),
        nominal_speed_m_s=None if speed is None else float(speed),
        max_gap_s=float(raw.get("max_gap_s", 30.0)),
        actions=str(raw.get("actions", "soft")),
        evidence=str(raw.get("evidence", "belief")),
        origin=origin,
    )


def _yaml(p: Path) -> dict[str, Any]:
    try:
        raw = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise TraceError(p, f"cannot read the bag topic mapping ({exc})") from exc
    if not isinstance(raw, dict):
        raise TraceError(p, "the bag topic mapping must be a mapping")
    return raw
