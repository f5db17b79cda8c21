"""Ingest: real traces into schema-checked Parquet; bad files rejected with a named reason."""

from __future__ import annotations

import shutil
import struct
from datetime import datetime
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import duckdb
import orjson
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.trace import (
    MAX_INFLATE,
    TOPICS,
    TraceMeta,
    TraceWriter,
    read_trace,
    schema_text,
)
from pipeline.stages.ingest import ingest_trace, trace_id
from tests.conftest import shared_mcaps
from tests.hostile import (
    Mutation,
    Retime,
    bomb_chunk,
    chunk_offsets,
    record_offsets,
    rewrite_trace,
    splice_after_header,
)


def _first_trace(small_raw: Path) -> Path:
    return sorted(small_raw.glob("*.mcap"))[0]


def test_ingest_writes_declared_tables(small_raw: Path, scratch: DataPaths) -> None:
    f = _first_trace(small_raw)
    m = ingest_trace(f, scratch)
    assert m.status == "ok" and m.rows["steps"] > 0
    steps = tables.read_partition("steps", scratch.steps, f.stem)
    beliefs = tables.read_partition("beliefs", scratch.beliefs, f.stem)
    truth = tables.read_partition("truth", scratch.truth, f.stem)
    assert steps["step"].to_list() == list(range(steps.height)) == truth["step"].to_list()
    sums = beliefs.group_by("step").agg(pl.col("prob").sum())["prob"]
    assert (sums - 1.0).abs().max() < 1e-3  # type: ignore[operator]
    assert steps["dt_s"][0] == 0 and (steps["dt_s"][1:] > 0).all()
    assert set(steps["action"].unique().to_list()) <= {0, 1, 2, 3}
    # DuckDB reads the same Hive-partitioned folder, with the trace column from the path
    got = duckdb.execute(
        "select trace, count(*) from read_parquet($g, hive_partitioning = true) group by trace",
        {"g": str(scratch.steps / "trace=*" / "part-0.parquet")},
    ).fetchall()
    assert got == [(f.stem, steps.height)]


def test_ingest_is_deterministic(small_raw: Path, tmp_path: Path) -> None:
    f = _first_trace(small_raw)
    outs = []
    for name in ("a", "b"):
        dp = DataPaths(tmp_path / name)
        ingest_trace(f, dp)
        outs.append(
            [
                tables.partition_file(getattr(dp, t), f.stem).read_bytes()
                for t in ("steps", "beliefs", "truth")
            ]
        )
    assert outs[0] == outs[1]


def _reason(dp: DataPaths, trace: str) -> tuple[str, bool]:
    rej = tables.read_partition("rejects", dp.rejects, trace)
    return rej["reason"][0], rej["partial"][0]


def test_truncated_trace_is_salvaged_as_partial(
    small_raw: Path, scratch: DataPaths, tmp_path: Path
) -> None:
    # cut inside the last chunk of the longest trace: the chunks before it stay readable
    f = max(small_raw.glob("*.mcap"), key=lambda p: len(chunk_offsets(p.read_bytes())))
    data = f.read_bytes()
    chunks = chunk_offsets(data)
    assert len(chunks) >= 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: chunks[-1] + 100])
    m = ingest_trace(cut, scratch)
    assert m.status == "partial"
    full = len(read_trace(f).messages["/nav/belief"])
    assert 0 < m.rows["steps"] < full
    reason, partial = _reason(scratch, "cut")
    assert partial and "cut.mcap" in reason and "truncated" in reason
    row = tables.read_partition("traces", scratch.traces, "cut").row(0, named=True)
    assert row["partial"] and row["n_steps"] == m.rows["steps"]


def test_bad_chunk_crc_is_named(small_raw: Path, scratch: DataPaths, tmp_path: Path) -> None:
    f = _first_trace(small_raw)
    data = bytearray(f.read_bytes())
    chunks = chunk_offsets(bytes(data))
    assert chunks, "the simulator writes chunked files"
    crc_at = chunks[0] + 9 + 8 + 8 + 8  # start, end, uncompressed size, then the CRC
    data[crc_at] ^= 0xFF
    bad = tmp_path / "badcrc.mcap"
    bad.write_bytes(bytes(data))
    m = ingest_trace(bad, scratch)
    assert m.status == "rejected"  # the first chunk holds step 0: nothing to salvage
    reason, _ = _reason(scratch, "badcrc")
    assert "badcrc.mcap" in reason and "CRC" in reason


def test_flipped_bytes_never_crash(small_raw: Path, scratch: DataPaths, tmp_path: Path) -> None:
    data = _first_trace(small_raw).read_bytes()
    for k, frac in enumerate((0.1, 0.35, 0.5, 0.75, 0.95)):
        b = bytearray(data)
        for j in range(8):
            b[int(len(b) * frac) + j] ^= 0x5A
        p = tmp_path / f"flip{k}.mcap"
        p.write_bytes(bytes(b))
        m = ingest_trace(p, scratch)
        assert m.status in ("ok", "partial", "rejected")
        if m.status != "ok":
            reason, _ = _reason(scratch, p.stem)
            assert p.name in reason


def test_missing_channel_is_rejected(tmp_path: Path, scratch: DataPaths) -> None:
    meta = TraceMeta("nochan", "robot", "w", "h", "m", 0, 0)
    topics = tuple(t for t in TOPICS if t != "/nav/observation")
    with TraceWriter(tmp_path / "nochan.mcap", meta, None, topics=topics) as w:
        w.message("/nav/action", 0, {"step": 0, "action": "stop"})
    assert ingest_trace(tmp_path / "nochan.mcap", scratch).status == "rejected"
    reason, _ = _reason(scratch, "nochan")
    assert "missing channels /nav/observation" in reason


def _foreign_schema_trace(path: Path, schema_name: str, encoding: str) -> None:
    with open(path, "wb") as stream:
        w = Writer(stream)
        w.start(profile="sitcost")
        meta = TraceMeta(path.stem, "robot", "w", "h", "m", 0, 0)
        w.add_metadata("sitcost.trace", meta.to_record())
        for topic, name in TOPICS.items():
            data = schema_text(name)
            if topic == "/nav/belief":
                name, data = schema_name, b'{"type": "object"}'
            sid = w.register_schema(name=name, encoding="jsonschema", data=data)
            enc = (
                encoding
                if topic == "/nav/belief" and encoding != "jsonschema-but-empty"
                else "json"
            )
            w.register_channel(topic=topic, message_encoding=enc, schema_id=sid)
        w.finish()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize(
    ("schema_name", "encoding", "fault"),
    [
        ("other.Belief", "json", "has schema 'other.Belief'"),
        ("sitcost.Belief", "cdr", "message encoding 'cdr'"),
        ("sitcost.Belief", "jsonschema-but-empty", "no complete step on all channels"),
    ],
)
def test_wrong_schema_is_rejected(
    tmp_path: Path, scratch: DataPaths, schema_name: str, encoding: str, fault: str
) -> None:
    p = tmp_path / "wrongschema.mcap"
    _foreign_schema_trace(p, schema_name, encoding)
    assert ingest_trace(p, scratch).status == "rejected"
    reason, _ = _reason(scratch, "wrongschema")
    assert fault in reason and "wrongschema.mcap" in reason


@pytest.mark.parametrize("folder", ["conformance", "rosbag2"])
def test_foreign_mcap_files_are_rejected_cleanly(folder: str, tmp_path: Path) -> None:
    files = shared_mcaps(folder)
    dp = DataPaths(tmp_path / "data")
    reasons = set()
    for i, f in enumerate(files):
        # conformance names repeat across folders: give each a unique trace id
        local = tmp_path / "in" / f"{i:03d}-{f.stem}.mcap"
        local.parent.mkdir(exist_ok=True)
        shutil.copyfile(f, local)
        m = ingest_trace(local, dp)
        assert m.status == "rejected", f
        reason, _ = _reason(dp, trace_id(local))  # a long stem gets a hashed id
        assert local.name in reason
        reasons.add(reason.split(": ", 1)[1].split(" (")[0])
    assert reasons <= {
        "not a sitcost trace",
        # ROS 2 bags go to the bag reader, which names the topics they lack
        "not a Nav2 execution log: lacks /particle_cloud or /amcl_pose; /odom or /tf",
        "truncated",
        "corrupt MCAP",
        "CRC mismatch",
    }, reasons
    if folder == "rosbag2":
        assert reasons == {
            "not a Nav2 execution log: lacks /particle_cloud or /amcl_pose; /odom or /tf"
        }


def test_inputs_outside_the_data_root_are_named_absolutely(
    small_raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    f = _first_trace(small_raw)
    monkeypatch.chdir(f.parent)
    dp = DataPaths(tmp_path / "data")
    ingest_trace(Path(f.name), dp)  # given relative to the working directory
    row = tables.read_partition("traces", dp.traces, f.stem).row(0, named=True)
    assert row["file"] == str(f.resolve())


# ------------------------------------------------------------------ hostile inputs (issue #11)
def _set(topic: str, i: int, field: str, value: object) -> Mutation:
    def mutate(t: str, k: int, msg: dict[str, Any]) -> object:
        if (t, k) != (topic, i):
            return msg
        if field == "":
            return value  # the whole message
        out = dict(msg)
        if value is _DROP:
            del out[field]
        else:
            out[field] = value
        return out

    return mutate


_DROP = object()


@pytest.mark.parametrize(
    ("mutation", "fault"),
    [
        (
            _set("/nav/action", 3, "", [1, 2, 3]),
            "/nav/action: message 3 is a JSON array, not an object",
        ),
        (_set("/nav/belief", 5, "states", _DROP), "/nav/belief: message 5 lacks field 'states'"),
        (_set("/truth/pose", 7, "cell", _DROP), "/truth/pose: message 7 lacks field 'cell'"),
        (
            _set("/nav/situation", 4, "route", 3),
            "/nav/situation: message 4: field route has type integer, expected array",
        ),
        (
            _set("/nav/situation", 2, "commanded_speed_cm_s", "fast"),
            "/nav/situation: message 2: field commanded_speed_cm_s has type string",
        ),
        (
            _set("/nav/situation", 6, "commanded_speed_cm_s", 0.0),
            "/nav/situation: message 6: commanded_speed_cm_s is 0.0, not a positive speed",
        ),
        (
            _set("/nav/situation", 6, "commanded_speed_cm_s", -30.0),
            "commanded_speed_cm_s is -30.0, not a positive speed",
        ),
    ],
)
def test_malformed_messages_are_one_line_rejections(
    small_raw: Path, scratch: DataPaths, tmp_path: Path, mutation: Mutation, fault: str
) -> None:
    bad = rewrite_trace(_first_trace(small_raw), tmp_path / "bad.mcap", message=mutation)
    m = ingest_trace(bad, scratch)
    assert m.status == "rejected"
    reason, _ = _reason(scratch, "bad")
    assert reason.startswith(f"{bad}: ") and fault in reason and "\n" not in reason


@pytest.mark.parametrize(
    ("noise", "fault"),
    [
        ('"loud"', "noise is a JSON str, not an object"),
        ('{"sensor_false": "x", "advance": [0.1, 0.8, 0.1], "turn_fail": 0.05}', "noise model"),
        ('{"sensor_false": 0.05, "advance": 3, "turn_fail": 0.05}', "noise model is malformed"),
    ],
)
def test_malformed_noise_metadata_is_rejected_at_ingest(
    small_raw: Path, scratch: DataPaths, tmp_path: Path, noise: str, fault: str
) -> None:
    out = tmp_path / "noisy.mcap"
    c = read_trace(_first_trace(small_raw))
    rec = c.meta.to_record() | {"trace": "noisy", "noise": noise}
    _rewrite_with_record(_first_trace(small_raw), out, rec)
    assert ingest_trace(out, scratch).status == "rejected"
    reason, _ = _reason(scratch, "noisy")
    assert reason.startswith(f"{out}: ") and fault in reason


def _rewrite_with_record(src: Path, out: Path, rec: dict[str, str]) -> None:
    """``src`` written again with its metadata record replaced by ``rec`` as it stands."""
    c = read_trace(src)
    with open(out, "wb") as stream:
        w = Writer(stream)
        w.start(profile="sitcost")
        ids = {}
        for topic, name in TOPICS.items():
            sid = w.register_schema(name=name, encoding="jsonschema", data=schema_text(name))
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        w.add_metadata("sitcost.trace", rec)
        assert c.world_text is not None
        w.add_attachment(0, 0, "world.yaml", "application/yaml", c.world_text.encode())
        n = len(c.messages["/nav/belief"])
        for i in range(n):
            for topic in TOPICS:
                if i < len(c.messages[topic]):
                    t = c.log_times[topic][i]
                    w.add_message(ids[topic], t, orjson.dumps(c.messages[topic][i]), t)
        w.finish()  # type: ignore[no-untyped-call]


_YEAR_NS = 365 * 86_400 * 10**9


@pytest.mark.parametrize(
    ("times", "fault"),
    [
        (lambda t, i, ns: ns + _YEAR_NS * (i >= 40), "the clock jumps 365.0 days at step 40"),
        (
            lambda t, i, ns: ns - 10**12 * (t == "/nav/action" and i == 9),
            "/nav/action: log times go backwards at message 9",
        ),
    ],
)
def test_clock_faults_are_rejected(
    small_raw: Path, scratch: DataPaths, tmp_path: Path, times: Retime, fault: str
) -> None:
    bad = rewrite_trace(_first_trace(small_raw), tmp_path / "clock.mcap", times=times)
    assert ingest_trace(bad, scratch).status == "rejected"
    reason, _ = _reason(scratch, "clock")
    assert fault in reason and reason.startswith(f"{bad}: ")


def test_decompression_bomb_is_rejected_before_inflating(
    small_raw: Path, scratch: DataPaths, tmp_path: Path
) -> None:
    data = _first_trace(small_raw).read_bytes()
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(splice_after_header(data, bomb_chunk(64 << 20)))
    assert bomb.stat().st_size < len(data) + 64 * 1024  # 64 MiB inside a few KB
    assert ingest_trace(bomb, scratch).status == "rejected"
    reason, _ = _reason(scratch, "bomb")
    assert f"claims {64 << 20} bytes uncompressed, over the limit of {MAX_INFLATE}" in reason
    # the limit is a setting: under a lower one, the simulator's own 64 KiB chunks still pass
    assert ingest_trace(_first_trace(small_raw), scratch, max_inflate=128 * 1024).status == "ok"
    small = tmp_path / "smallbomb.mcap"
    small.write_bytes(splice_after_header(data, bomb_chunk(1 << 20)))
    assert ingest_trace(small, scratch, max_inflate=512 * 1024).status == "rejected"


@pytest.mark.parametrize(
    ("claim", "fault"),
    [
        (2**31, "bytes, past the end of the file"),  # read into one buffer before
        (2**62, "bytes, past the end of the file"),
    ],
)
def test_a_huge_record_length_is_named_not_allocated(
    small_raw: Path, scratch: DataPaths, tmp_path: Path, claim: int, fault: str
) -> None:
    data = bytearray(_first_trace(small_raw).read_bytes())
    pos = chunk_offsets(bytes(data))[0]
    data[pos + 1 : pos + 9] = struct.pack("<Q", claim)  # the first chunk claims GiBs
    bad = tmp_path / "huge.mcap"
    bad.write_bytes(bytes(data))
    assert ingest_trace(bad, scratch).status == "rejected"
    reason, _ = _reason(scratch, "huge")
    assert fault in reason and "MemoryError" not in reason and "OverflowError" not in reason


def test_world_hash_from_the_attachment_never_names_a_path(
    small_raw: Path, scratch: DataPaths, tmp_path: Path
) -> None:
    target = tmp_path / "outside"
    real = read_trace(_first_trace(small_raw)).meta.world_hash
    for i, claim in enumerate((str(target), "../../outside", "x/../../y")):
        f = rewrite_trace(
            _first_trace(small_raw), tmp_path / f"claim{i}.mcap", meta={"world_hash": claim}
        )
        assert ingest_trace(f, scratch).status == "ok"
        row = tables.read_partition("traces", scratch.traces, f.stem).row(0, named=True)
        assert row["world_hash"] == real  # computed from the attached text
    assert not list(tmp_path.rglob("outside*")) and not list(tmp_path.rglob("y.yaml"))
    assert sorted(p.name for p in scratch.worlds.iterdir()) == [f"{real}.yaml"]
    # without an attachment, the claim names the world: it must be a hash
    f = rewrite_trace(
        _first_trace(small_raw),
        tmp_path / "bare.mcap",
        meta={"world_hash": "../x"},
        world_text=None,
    )
    assert ingest_trace(f, scratch).status == "rejected"
    assert "metadata world_hash '../x' is not a hex hash" in _reason(scratch, "bare")[0]


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ("name: [unclosed\n  nodes: {", "attachment world.yaml: not valid YAML"),
        ("- a list\n- not a mapping\n", "top level must be a mapping"),
        ("a: &x [1, 2]\nb: *x\n", "YAML aliases are not allowed"),
    ],
)
def test_malformed_world_attachment_is_a_one_line_rejection(
    small_raw: Path, scratch: DataPaths, tmp_path: Path, text: str, fault: str
) -> None:
    f = rewrite_trace(_first_trace(small_raw), tmp_path / "badworld.mcap", world_text=text)
    assert ingest_trace(f, scratch).status == "rejected"
    reason, _ = _reason(scratch, "badworld")
    assert fault in reason and "\n" not in reason and reason.startswith(f"{f}: ")
    assert not scratch.worlds.exists() or not list(scratch.worlds.iterdir())


def test_damage_after_the_data_section_loses_nothing(
    small_raw: Path, scratch: DataPaths, tmp_path: Path
) -> None:
    f = _first_trace(small_raw)
    data = bytearray(f.read_bytes())
    ends = [pos for op, pos in record_offsets(bytes(data)) if op == 0x0F]  # DataEnd
    assert ends
    summary = ends[0] + 9 + 4  # the first record of the summary section
    data[summary + 1 : summary + 9] = struct.pack("<Q", 2**40)  # its length: past the end
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    m = ingest_trace(bad, scratch)
    assert m.status == "ok" and m.rows["steps"] == len(read_trace(f).messages["/nav/belief"])
    row = tables.read_partition("traces", scratch.traces, "index").row(0, named=True)
    assert not row["partial"] and row["partial_reason"].startswith("nothing lost: ")
    assert not tables.partition_file(scratch.rejects, "index").exists()


def test_a_salvaged_trace_says_what_it_lost(
    small_raw: Path, scratch: DataPaths, tmp_path: Path
) -> None:
    f = max(small_raw.glob("*.mcap"), key=lambda p: len(chunk_offsets(p.read_bytes())))
    data = f.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: chunk_offsets(data)[-1] + 100])
    m = ingest_trace(cut, scratch)
    total = len(read_trace(f).messages["/nav/belief"])
    reason, partial = _reason(scratch, "cut")
    n = m.rows["steps"]
    assert partial and f"salvaged {n} of {total} steps (lost {total - n})" in reason
    assert f"of {len(data[: chunk_offsets(data)[-1] + 100])}" in reason  # where reading stopped


def _rewritten(src: Path, dst: Path, timezone: str | None) -> Path:
    """A copy of a real trace through the plain mcap writer, its metadata's ``timezone`` set or
    (None) removed as traces before time zones had it, with the old Observation schema form."""
    old_observation = b'{"title": "Observation", "oneOf": [{"type": "object"}]}'
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out)
        w.start(profile="sitcost", library="sitcost")
        ids: dict[int, int] = {}
        for sch, ch, msg in reader.iter_messages(log_time_order=False):
            if ch.id not in ids:
                assert sch is not None
                data = old_observation if sch.name == "sitcost.Observation" else sch.data
                sid = w.register_schema(name=sch.name, encoding=sch.encoding, data=data)
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(ids[ch.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        for m in reader.iter_metadata():
            rec = dict(m.metadata)
            rec.pop("timezone")
            if timezone is not None:
                rec["timezone"] = timezone
            w.add_metadata(m.name, rec)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()  # type: ignore[no-untyped-call]
    return dst


def test_old_traces_read_as_utc_and_features_are_local(
    small_raw: Path, tmp_path: Path, scratch: DataPaths
) -> None:
    f = _first_trace(small_raw)
    old = _rewritten(f, tmp_path / "old-0000.mcap", None)
    assert read_trace(old).meta.timezone == "UTC"
    for p in (f, old):
        assert ingest_trace(p, scratch).status == "ok"
    new_steps = tables.read_partition("steps", scratch.steps, f.stem)
    old_steps = tables.read_partition("steps", scratch.steps, "old-0000")
    t_ns = old_steps["t_ns"].to_numpy()
    # the old naive convention: the log time's UTC clock is the situation's clock
    assert (old_steps["time_of_day_s"].to_numpy() == t_ns // 10**9 % 86400).all()
    assert (old_steps["day_of_week"].to_numpy() == (t_ns // (86400 * 10**9) + 4) % 7).all()
    # the same instants in the site's zone, America/New_York (stdlib zoneinfo as the reference)
    ny = [datetime.fromtimestamp(t // 10**9, tz=ZoneInfo("America/New_York")) for t in t_ns]
    assert new_steps["time_of_day_s"].to_list() == [
        t.hour * 3600 + t.minute * 60 + t.second for t in ny
    ]
    assert new_steps["day_of_week"].to_list() == [t.isoweekday() % 7 for t in ny]


def test_unknown_time_zone_is_rejected(small_raw: Path, tmp_path: Path, scratch: DataPaths) -> None:
    bad = _rewritten(_first_trace(small_raw), tmp_path / "mars.mcap", "Mars/Olympus_Mons")
    assert ingest_trace(bad, scratch).status == "rejected"
    reason, _ = _reason(scratch, "mars")
    assert "mars.mcap" in reason and "Mars/Olympus_Mons" in reason and "\n" not in reason
