"""The execution trace: one MCAP file per run, and its reader.

Channels (JSON messages, JSON Schema from ``schemas/mcap/``): ``/nav/belief``, ``/nav/action``,
``/nav/observation``, ``/nav/situation`` and, in simulation only, ``/truth/pose``; a writer may
add Foxglove's well-known channels (formats/foxglove.py), which the reader leaves alone. Log times
are Unix UTC ns. Metadata ``sitcost.trace`` holds the world, its hash, the model hash and noise,
the seed, the start time and the site's IANA ``timezone`` (absent in older traces = ``UTC``, their
naive convention); the world spec text is attached as ``world.yaml`` so that a trace is
interpretable on its own. The header's library field is ``sitcost <version>``.
Files are chunked, zstd-compressed, indexed, with CRCs; written to a temporary name and renamed.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import orjson
from mcap.records import Attachment, Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

import pipeline
from pipeline.core import paths
from pipeline.core.errors import TraceError
from pipeline.formats._mcap import MAX_INFLATE, Progress, describe_fault, records
from pipeline.formats.foxglove import WELL_KNOWN
from pipeline.model.clock import DEFAULT_ZONE, TimeZoneError, zone

__all__ = [
    "CHUNK_SIZE",
    "LIBRARY",
    "MAX_INFLATE",
    "META_NAME",
    "PROFILE",
    "REQUIRED_TOPICS",
    "TOPICS",
    "WORLD_ATTACHMENT",
    "TraceContents",
    "TraceMeta",
    "TraceWriter",
    "read_trace",
    "schema_text",
]

PROFILE = "sitcost"
META_NAME = "sitcost.trace"
WORLD_ATTACHMENT = "world.yaml"
TOPICS: dict[str, str] = {
    "/nav/belief": "sitcost.Belief",
    "/nav/action": "sitcost.Action",
    "/nav/observation": "sitcost.Observation",
    "/nav/situation": "sitcost.Situation",
    "/truth/pose": "sitcost.TruePose",
}
REQUIRED_TOPICS = ("/nav/belief", "/nav/action", "/nav/observation", "/nav/situation")
LIBRARY = f"sitcost {pipeline.__version__}"
CHUNK_SIZE = 64 * 1024  # small chunks: a truncated file loses at most this much (uncompressed)


def schema_text(name: str) -> bytes:
    """The JSON Schema of one message type, as declared in schemas/mcap/."""
    return (paths.SCHEMAS / "mcap" / f"{name}.json").read_bytes()


@dataclass(frozen=True)
class TraceMeta:
    """What a trace says about itself (the ``sitcost.trace`` metadata record)."""

    trace: str
    kind: str  # "robot" or "grid"
    world: str
    world_hash: str
    model_hash: str
    seed: int
    start_ns: int  # Unix UTC ns of step 0 (older traces: naive local time as if UTC)
    noise: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, str] = field(default_factory=dict)
    timezone: str = DEFAULT_ZONE  # the site's IANA zone: local situation features come from it

    def to_record(self) -> dict[str, str]:
        rec = {
            "trace": self.trace,
            "kind": self.kind,
            "world": self.world,
            "world_hash": self.world_hash,
            "model_hash": self.model_hash,
            "seed": str(self.seed),
            "start_ns": str(self.start_ns),
            "noise": orjson.dumps(self.noise, option=orjson.OPT_SORT_KEYS).decode(),
            "timezone": self.timezone,
        }
        rec.update(self.extra)
        return rec

    @classmethod
    def from_record(cls, rec: dict[str, str], origin: str) -> TraceMeta:
        try:
            known = {
                "trace",
                "kind",
                "world",
                "world_hash",
                "model_hash",
                "seed",
                "start_ns",
                "noise",
                "timezone",
            }
            tz = rec.get("timezone", DEFAULT_ZONE)
            zone(tz)
            return cls(
                trace=rec["trace"],
                kind=rec["kind"],
                world=rec["world"],
                world_hash=rec["world_hash"],
                model_hash=rec["model_hash"],
                seed=int(rec["seed"]),
                start_ns=int(rec["start_ns"]),
                noise=orjson.loads(rec["noise"]),
                extra={k: v for k, v in rec.items() if k not in known},
                timezone=tz,
            )
        except TimeZoneError as exc:
            raise TraceError(origin, f"metadata {META_NAME}: {exc}") from exc
        except (KeyError, ValueError, orjson.JSONDecodeError) as exc:
            raise TraceError(origin, f"metadata {META_NAME} is malformed ({exc!r})") from exc

    def __post_init__(self) -> None:
        if not isinstance(self.noise, dict):
            raise ValueError(f"noise is a JSON {type(self.noise).__name__}, not an object")


class TraceWriter:
    """Writes one trace atomically: use as a context manager, then call ``message`` per record.

    On an exception inside the ``with`` block the temporary file is removed and nothing appears.
    """

    def __init__(
        self,
        path: Path,
        meta: TraceMeta,
        world_text: str | None,
        topics: tuple[str, ...] = tuple(TOPICS),
    ) -> None:
        self.path = Path(path)
        self.meta = meta
        self.world_text = world_text
        self.topics = topics
        self._tmp = self.path.with_name(
            f".{self.path.name}.{socket.gethostname()}.{os.getpid()}.tmp"
        )
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._seq = 0

    def __enter__(self) -> TraceWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self._tmp, "wb")
        w = Writer(
            self._stream,
            chunk_size=CHUNK_SIZE,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        w.start(profile=PROFILE, library=LIBRARY)
        for topic in self.topics:
            name = TOPICS[topic] if topic in TOPICS else WELL_KNOWN[topic]
            sid = w.register_schema(name=name, encoding="jsonschema", data=schema_text(name))
            self._channels[topic] = w.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        w.add_metadata(META_NAME, self.meta.to_record())
        if self.world_text is not None:
            w.add_attachment(
                create_time=self.meta.start_ns,
                log_time=self.meta.start_ns,
                name=WORLD_ATTACHMENT,
                media_type="application/yaml",
                data=self.world_text.encode(),
            )
        self._writer = w
        return self

    def message(self, topic: str, t_ns: int, msg: dict[str, Any]) -> None:
        """Append one message; ``t_ns`` is its log time (the step's wall-clock time)."""
        assert self._writer is not None, "use TraceWriter as a context manager"
        self._writer.add_message(
            self._channels[topic],
            log_time=t_ns,
            publish_time=t_ns,
            sequence=self._seq,
            data=orjson.dumps(msg),
        )
        self._seq += 1

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self._stream is not None
        try:
            if exc_type is None and self._writer is not None:
                self._writer.finish()  # type: ignore[no-untyped-call]
                self._stream.flush()
                os.fsync(self._stream.fileno())
        finally:
            self._stream.close()
        if exc_type is None:
            os.replace(self._tmp, self.path)
        else:
            self._tmp.unlink(missing_ok=True)


@dataclass
class TraceContents:
    """Everything read from one trace: decoded messages per topic, in file order."""

    path: Path
    meta: TraceMeta
    world_text: str | None
    messages: dict[str, list[dict[str, Any]]]
    log_times: dict[str, list[int]]
    partial: str | None = None  # why reading stopped early, when the file is truncated/corrupt
    label: str = ""  # how errors name the file
    note: str = ""  # damage that lost nothing (the summary after a whole data section)


_MAX_NS = 2**63 - 1  # log times are int64 ns in every table


def read_trace(
    path: Path,
    *,
    salvage: bool = True,
    label: str | None = None,
    max_inflate: int = MAX_INFLATE,
) -> TraceContents:
    """Read and check one trace.

    Raises TraceError naming the file and the fault: not MCAP, foreign profile or encoding,
    wrong or missing schemas, missing channels or metadata, undecodable messages, a message that
    is not a JSON object, a log time past int64, a chunk inflating past ``max_inflate`` bytes.
    A file that breaks off after a good start (truncated, corrupt chunk) is salvaged up to the
    last readable record when ``salvage`` is set, with ``partial`` saying why; otherwise that is
    an error too. Damage after the data section (summary, indexes) loses nothing: ``partial``
    is then None and ``note`` says what was damaged. ``label`` names the file in errors
    (default: the path as given).
    """
    path = Path(path)
    name = label or str(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}  # channel id -> (topic, schema name)
    messages: dict[str, list[dict[str, Any]]] = {t: [] for t in TOPICS}
    log_times: dict[str, list[int]] = {t: [] for t in TOPICS}
    meta_rec: dict[str, str] | None = None
    world_text: str | None = None
    partial: str | None = None
    note = ""
    seen_any = False
    profile = ""
    progress = Progress()
    try:
        stream = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise TraceError(name, f"cannot open ({exc.strerror})") from exc
    with stream:
        try:
            for rec in records(
                stream,
                max_inflate=max_inflate,
                attachments=True,
                data_crc=True,
                progress=progress,
            ):
                seen_any = True
                if isinstance(rec, Header):
                    profile = rec.profile
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = _check_channel(name, rec, schemas)
                elif isinstance(rec, tuple):
                    ch, log_time, data = rec
                    if ch not in channels:
                        raise TraceError(name, f"message on undeclared channel {ch}")
                    topic = channels[ch][0]
                    if not topic:
                        continue  # a foreign extra channel
                    try:
                        msg = orjson.loads(data)
                    except orjson.JSONDecodeError as exc:
                        raise TraceError(
                            name,
                            f"undecodable JSON message on {topic} (message {len(messages[topic])})",
                        ) from exc
                    if not isinstance(msg, dict):
                        raise TraceError(
                            name,
                            f"{topic}: message {len(messages[topic])} is a JSON "
                            f"{_json_kind(msg)}, not an object",
                        )
                    if log_time > _MAX_NS:
                        raise TraceError(
                            name,
                            f"{topic}: message {len(messages[topic])} has log time {log_time} ns, "
                            "past the year 2262 (int64 ns)",
                        )
                    messages[topic].append(msg)
                    log_times[topic].append(log_time)
                elif isinstance(rec, Metadata) and rec.name == META_NAME:
                    meta_rec = dict(rec.metadata)
                elif isinstance(rec, Attachment) and rec.name == WORLD_ATTACHMENT:
                    try:
                        world_text = rec.data.decode()
                    except UnicodeDecodeError as exc:
                        raise TraceError(
                            name, f"attachment {WORLD_ATTACHMENT} is not UTF-8 text ({exc.reason})"
                        ) from exc
        except TraceError:
            raise
        except Exception as exc:  # any failure of the reader itself means a corrupt file
            fault = describe_fault(exc)
            if progress.data_end and meta_rec is not None:
                note = f"nothing lost: the data section is whole, the summary after it is not ({fault})"
            elif not (salvage and seen_any and meta_rec is not None and messages["/nav/belief"]):
                raise TraceError(name, fault) from exc
            else:
                partial = f"{fault}; reading stopped at byte {progress.offset} of {_size(stream)}"
    if not seen_any:
        raise TraceError(name, "empty file")
    if meta_rec is None:
        raise TraceError(
            name, f"not a sitcost trace (profile {profile!r}, no {META_NAME} metadata)"
        )
    missing = [t for t in REQUIRED_TOPICS if t not in {c[0] for c in channels.values()}]
    if missing:
        raise TraceError(name, f"missing channels {', '.join(missing)}")
    meta = TraceMeta.from_record(meta_rec, name)
    return TraceContents(path, meta, world_text, messages, log_times, partial, name, note)


def _size(stream: IO[bytes]) -> int:
    return os.fstat(stream.fileno()).st_size


def _json_kind(value: object) -> str:
    kinds = {list: "array", str: "string", int: "number", float: "number", bool: "boolean"}
    return "null" if value is None else kinds.get(type(value), type(value).__name__)


def _check_channel(name: str, ch: Channel, schemas: dict[int, Schema]) -> tuple[str, str]:
    """A channel of ours must carry JSON under the JSON Schema name declared for its topic.

    The schema text itself may be an older or newer version of ours (logs outlive code), so it
    is not compared; ingest checks every field it reads instead.
    """
    if ch.topic not in TOPICS:
        return ("", "")  # foreign extra channels are ignored, not fatal
    want = TOPICS[ch.topic]
    if ch.message_encoding != "json":
        raise TraceError(
            name,
            f"channel {ch.topic} has message encoding {ch.message_encoding!r}, expected 'json'",
        )
    sch = schemas.get(ch.schema_id)
    if sch is None or sch.name != want or sch.encoding != "jsonschema":
        got = "none" if sch is None else f"{sch.name!r} ({sch.encoding})"
        raise TraceError(name, f"channel {ch.topic} has schema {got}, expected {want!r}")
    return (ch.topic, want)
