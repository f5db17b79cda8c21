"""ROS 2 bags (rosbag2 folders, bare ROS 2 MCAP files) as execution traces: the topic config,
bag discovery, message types, the CDR cursor, one decoder per role, and the reader."""

from pipeline.formats.rosbag.cdr import particle_array, yaw_of
from pipeline.formats.rosbag.config import (
    ACTION_MODELS,
    CONFIG_NAME,
    DEFAULT_CONFIG,
    EVIDENCE_MODES,
    GOAL_ROLES,
    ROLE_TYPES,
    BagConfig,
    config_key,
    load_config,
    parse_config,
)
from pipeline.formats.rosbag.contents import BagContents, Clouds, Series
from pipeline.formats.rosbag.discovery import PROFILE, bag_files, is_bag
from pipeline.formats.rosbag.reader import MIN_UTC_NS, needed, read_bag
from pipeline.formats.rosbag.typestore import (
    COMPUTE_ROUTE_EVENT,
    EXTRA_MSGS,
    MSGDEF_SEP,
    NAVIGATE_EVENT,
    PARTICLE,
    PARTICLE_CLOUD,
    REFERENCE,
    ROUTE_EVENT,
    TRUE_POSE,
    bag_typestore,
    msgdef_text,
)

__all__ = [
    "ACTION_MODELS",
    "COMPUTE_ROUTE_EVENT",
    "CONFIG_NAME",
    "DEFAULT_CONFIG",
    "EVIDENCE_MODES",
    "EXTRA_MSGS",
    "GOAL_ROLES",
    "MIN_UTC_NS",
    "MSGDEF_SEP",
    "NAVIGATE_EVENT",
    "PARTICLE",
    "PARTICLE_CLOUD",
    "PROFILE",
    "REFERENCE",
    "ROLE_TYPES",
    "ROUTE_EVENT",
    "TRUE_POSE",
    "BagConfig",
    "BagContents",
    "Clouds",
    "Series",
    "bag_files",
    "bag_typestore",
    "config_key",
    "is_bag",
    "load_config",
    "msgdef_text",
    "needed",
    "parse_config",
    "particle_array",
    "read_bag",
    "yaw_of",
]
