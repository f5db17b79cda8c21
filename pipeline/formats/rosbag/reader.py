"""ROS 2 bags as execution traces: the reader of rosbag2 folders and bare ROS 2 MCAP files.

A bag is a rosbag2 folder (``metadata.yaml`` + ``.mcap`` files) or one MCAP file of profile
``ros2`` with ``cdr`` messages under ``ros2msg`` schemas; the topics are named by the config
(config.py). Goals come from NavigateToPose or nav2_route action goals (their send_goal service
introspection events) where recorded, else from ``/goal_pose``. A truncated or corrupt bag
yields its readable prefix with the reason it stopped.
"""

from __future__ import annotations

from pathlib import Path

from mcap.records import Channel, Header, Metadata, Schema

from pipeline.core.errors import TraceError, YamlError
from pipeline.core.yamlsafe import load_yaml
from pipeline.formats._mcap import Progress, describe_fault, records
from pipeline.formats.rosbag.config import ACTION_ROLES, ROLE_TYPES, BagConfig
from pipeline.formats.rosbag.contents import BagContents, build_contents
from pipeline.formats.rosbag.decoders import Collect, Decoder, channel_decoder
from pipeline.formats.rosbag.discovery import PROFILE, bag_files
from pipeline.formats.rosbag.typestore import channel_store

# Stamps before 2001-09-09 (1e9 s) are not UTC: a bag recorded in simulated time.
MIN_UTC_NS = 1_000_000_000 * 1_000_000_000
_MAX_CUSTOM = 4096  # characters kept of one custom_data value


def read_bag(path: Path, cfg: BagConfig, *, label: str | None = None) -> BagContents:
    """Read one bag's Nav2 topics (see the module docstring).

    Raises TraceError naming the bag and the fault: not a bag, foreign encoding, needed topics
    missing, a needed topic of an unknown type, wrong frames, undecodable messages. A bag that
    breaks off (truncated file, corrupt chunk) gives what was read before, with ``partial``.
    """
    path = Path(path)
    name = label or str(path)
    files = bag_files(path, name)
    want = {topic: role for role, topic in cfg.topics.items()}
    schemas: dict[int, Schema] = {}
    channel_role: dict[int, tuple[str, Decoder] | None] = {}
    topics: dict[str, str] = {}
    custom: dict[str, str] = {}
    defs: dict[str, str] = {}
    out = Collect()
    n_msgs = decoded = 0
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
                        decoded += len(data)
                        if decoded > cfg.max_bag_bytes:
                            raise TraceError(
                                name,
                                f"its messages pass {cfg.max_bag_bytes} bytes decoded, the cap "
                                f"max_bag_bytes ({cfg.origin}): raise it there for longer bags",
                            )
                        topic = cfg.topics[handler[0]]
                        _decode(handler[1], data, log_time, out, shown, topic, topics[topic])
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
                        text = rec.metadata.get("serialized_metadata", "")
                        custom.update(_custom_data(text, shown))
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
            _decode(fn, data, log_time, out, name, cfg.topics["tf"], topics[cfg.topics["tf"]])
    _check_topics(name, topics, cfg)
    return build_contents(path, name, topics, custom, out, n_msgs, partial, cfg)


def _decode(
    fn: Decoder, data: bytes, log_time: int, out: Collect, label: str, topic: str, type_: str
) -> None:
    """One message through its decoder; any failure of the decoding is the message's fault."""
    try:
        fn(data, log_time, out)
    except TraceError:
        raise
    except RecursionError as exc:
        raise TraceError(
            label, f"undecodable {type_} message on {topic} (nested too deep)"
        ) from exc
    except Exception as exc:  # the message does not fit its schema: struct, index, text errors
        why = " ".join(str(exc).split())[:120] or type(exc).__name__
        raise TraceError(
            label, f"undecodable {type_} message on {topic}: it does not fit its schema ({why})"
        ) from exc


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


def _custom_data(text: str, label: str) -> dict[str, str]:
    """The rosbag2 metadata record's custom_data (through the bounded loader: a record over its
    bounds is the bag's reject; one that is not a mapping says nothing)."""
    try:
        info = load_yaml(text, f"{label}: rosbag2 metadata record")
    except YamlError as exc:
        if exc.fault.startswith("not valid YAML"):
            return {}
        raise TraceError(exc.path, exc.fault) from exc
    data = info.get("custom_data") if isinstance(info, dict) else None
    if not isinstance(data, dict):
        return {}
    return {str(k): str(v)[:_MAX_CUSTOM] for k, v in data.items() if _is_text(v)}


def _is_text(v: object) -> bool:
    return isinstance(v, str | int | float) and not isinstance(v, bool)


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
