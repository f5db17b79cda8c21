"""Ingest of the project's own MCAP traces: one trace -> steps, beliefs, truth and traces partitions.

A trace that cannot be read is rejected with a one-line reason (rejects table); one that breaks
off is salvaged up to the last step present on every channel and flagged as partial.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import orjson
import polars as pl
import pyarrow as pa

from pipeline.core.atomic import write_atomic
from pipeline.core.errors import SchemaError, TraceError, WorldSpecError, YamlError
from pipeline.core.manifest import Manifest
from pipeline.core.paths import DataPaths
from pipeline.core.yamlsafe import load_yaml
from pipeline.formats.catalog import noise_from_json
from pipeline.formats.trace import (
    MAX_INFLATE,
    REQUIRED_TOPICS,
    TOPICS,
    WORLD_ATTACHMENT,
    TraceContents,
    read_trace,
    schema_text,
)
from pipeline.model import clock
from pipeline.model.pomdp import ACTIONS, FEATURES
from pipeline.model.world import parse_world
from pipeline.stages.ingest.common import (
    WORLD_HASH,
    Landing,
    clear,
    display_path,
    internal_fault,
    land,
    reject,
    trace_id,
)

GRID_ACTIONS = ("up", "down", "left", "right", "wait")
_ACTION = {a: i for i, a in enumerate(ACTIONS + GRID_ACTIONS)}
_FEATURE = {f: i for i, f in enumerate(FEATURES)}


# Longest gap between two steps of one run: a larger one is a clock that jumped (a year's jump
# made one event weigh 1.4e6), not a robot that waited.
MAX_STEP_GAP_S = 3600.0


def common_steps(contents: TraceContents) -> int:
    """Number of leading steps 0..n-1 present on every required channel, in order."""
    n = min(len(contents.messages[t]) for t in REQUIRED_TOPICS)
    for topic in REQUIRED_TOPICS:
        msgs = contents.messages[topic]
        for i in range(n):
            if msgs[i].get("step") != i:
                raise TraceError(
                    contents.label,
                    f"{topic}: message {i} has step "
                    f"{msgs[i].get('step')!r}, expected {i} (out of order or gaps)",
                )
    if n == 0:
        raise TraceError(contents.label, "no complete step on all channels")
    return n


def _field(contents: TraceContents, topic: str, i: int, name: str) -> Any:
    try:
        return contents.messages[topic][i][name]
    except KeyError as exc:
        raise TraceError(contents.label, f"{topic}: message {i} lacks field {name!r}") from exc


def steps_table(contents: TraceContents, n: int) -> pl.DataFrame:
    """One row per step: time, action, observation and situation features."""
    acts = contents.messages["/nav/action"]
    obs = contents.messages["/nav/observation"]
    sit = contents.messages["/nav/situation"]
    t_ns = np.asarray(contents.log_times["/nav/situation"][:n], dtype=np.int64)
    try:
        action = [_ACTION[a["action"]] for a in acts[:n]]
        observation = [
            _FEATURE[o["left"]] * 9 + _FEATURE[o["front"]] * 3 + _FEATURE[o["right"]]
            if "window" not in o
            else -1
            for o in obs[:n]
        ]
        window = ["/".join(o["window"]) if "window" in o else "" for o in obs[:n]]
    except (KeyError, TypeError) as exc:
        raise TraceError(contents.label, f"unknown or missing action/feature value {exc}") from exc
    extra = [
        orjson.dumps(m["extra"], option=orjson.OPT_SORT_KEYS).decode() if "extra" in m else ""
        for m in sit[:n]
    ]
    cols = {
        k: [_field(contents, "/nav/situation", i, k) for i in range(n)]
        for k in ("commanded_speed_cm_s", "measured_speed_cm_s", "goal", "leg", "prior_arc")
    }
    routes = [_field(contents, "/nav/situation", i, "route") for i in range(n)]
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum([len(r) for r in routes], out=offsets[1:])
    flat = np.fromiter((a for r in routes for a in r), dtype=np.int32, count=int(offsets[-1]))
    route = pl.Series("route", pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat)))
    dt = np.diff(t_ns, prepend=t_ns[0]) / 1e9
    if (dt < 0).any():
        raise TraceError(contents.label, "/nav/situation: log times go backwards")
    # log times are UTC; the situation's time of day and day of week are the site's local ones
    local = clock.local_fields(t_ns, contents.meta.timezone)
    return pl.DataFrame(
        {
            "step": np.arange(n, dtype=np.int32),
            "t_ns": t_ns,
            "dt_s": dt,
            "action": np.asarray(action, dtype=np.int8),
            "observation": np.asarray(observation, dtype=np.int8),
            "commanded_speed_cm_s": cols["commanded_speed_cm_s"],
            "measured_speed_cm_s": cols["measured_speed_cm_s"],
            "goal": [str(g) for g in cols["goal"]],
            "leg": cols["leg"],
            "prior_arc": cols["prior_arc"],
            "route": route,
            "time_of_day_s": local["time_of_day_s"],
            "day_of_week": local["day_of_week"],
            "window": window,
            "extra": extra,
        }
    )


def beliefs_table(contents: TraceContents, n: int) -> pl.DataFrame:
    """Sparse belief rows (step, state, prob), sorted by step then state."""
    msgs = contents.messages["/nav/belief"][:n]
    lengths = [len(m["states"]) for m in msgs]
    if any(len(m["probs"]) != k for m, k in zip(msgs, lengths, strict=True)):
        raise TraceError(contents.label, "/nav/belief: states and probs differ in length")
    step = np.repeat(np.arange(n, dtype=np.int32), lengths)
    state = np.fromiter((s for m in msgs for s in m["states"]), dtype=np.int32, count=len(step))
    prob = np.fromiter((p for m in msgs for p in m["probs"]), dtype=np.float32, count=len(step))
    sums = np.bincount(step, weights=prob, minlength=n)
    bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-3)
    if bad.size:
        raise TraceError(
            contents.label, f"/nav/belief: step {int(bad[0])} sums to {sums[bad[0]]:.4f}, not 1"
        )
    return pl.DataFrame({"step": step, "state": state, "prob": prob}).sort(["step", "state"])


def truth_table(contents: TraceContents, n: int) -> pl.DataFrame | None:
    """Ground-truth pose per step, or None when the trace has no truth channel."""
    msgs = contents.messages["/truth/pose"]
    if len(msgs) < n:
        return None
    msgs = msgs[:n]
    return pl.DataFrame(
        {
            "step": np.asarray([m["step"] for m in msgs], dtype=np.int32),
            "state": np.asarray([m["state"] for m in msgs], dtype=np.int32),
            "cell": np.asarray([m["cell"] for m in msgs], dtype=np.int32),
            "heading": np.asarray([m["heading"] for m in msgs], dtype=np.int8),
            "slowdown": np.asarray([m.get("slowdown", 1.0) for m in msgs], dtype=np.float32),
        }
    )


def traces_row(
    contents: TraceContents, n: int, has_truth: bool, world_hash: str | None = None
) -> pl.DataFrame:
    """The trace's row; ``world_hash`` is the hash computed from its attachment (default: the
    metadata's, for a trace without one)."""
    m = contents.meta
    return pl.DataFrame(
        {
            "file": [contents.label],
            "kind": [m.kind],
            "world": [m.world],
            "world_hash": [world_hash or m.world_hash],
            "model_hash": [m.model_hash],
            "seed": [m.seed],
            "start_ns": [m.start_ns],
            "n_steps": [n],
            "partial": [contents.partial is not None],
            "partial_reason": [contents.partial or contents.note],
            "has_truth": [has_truth],
            "noise": [orjson.dumps(m.noise, option=orjson.OPT_SORT_KEYS).decode()],
            "meta": [orjson.dumps(m.to_record(), option=orjson.OPT_SORT_KEYS).decode()],
        }
    )


@cache
def _validator(topic: str) -> jsonschema.protocols.Validator:
    doc = orjson.loads(schema_text(TOPICS[topic]))
    cls = jsonschema.validators.validator_for(doc)
    return cls(doc)


def diagnose(contents: TraceContents, n: int) -> str | None:
    """The first message among the first ``n`` of each channel that breaks its declared JSON
    Schema, as "<channel>: message <i>: field <f> <what is wrong>"; None if all conform.

    Run only once building the tables has failed: validating every message up front would
    cost more than ingest itself. Unknown extra fields are not faults (logs outlive code)."""
    for topic in (*REQUIRED_TOPICS, "/truth/pose"):
        check = _validator(topic)
        for i, msg in enumerate(contents.messages[topic][:n]):
            for err in check.iter_errors(msg):
                if err.validator == "additionalProperties":
                    continue
                where = ".".join(str(p) for p in err.absolute_path) or "(the message)"
                if err.validator == "required":
                    missing = str(err.message).split("'")[1] if "'" in err.message else "?"
                    return f"{topic}: message {i} lacks field {missing!r}"
                if err.validator == "type":
                    return (
                        f"{topic}: message {i}: field {where} has type {_kind(err.instance)}, "
                        f"expected {err.validator_value}"
                    )
                return f"{topic}: message {i}: field {where} {_short(err.message)}"
    return None


def _kind(v: object) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", float: "number"}
    return "null" if v is None else "integer" if type(v) is int else names.get(type(v), "value")


def _short(text: str, limit: int = 120) -> str:
    one = " ".join(text.split())
    return one if len(one) <= limit else one[: limit - 3] + "..."


def check_values(contents: TraceContents, steps: pl.DataFrame) -> None:
    """Values that parse but would poison training: raises TraceError naming the channel, the
    message and the value. Commanded speed must be a positive, finite cm/s on robot traces (an
    event's weight divides by it); log times may not go backwards on any channel nor jump by
    more than MAX_STEP_GAP_S between steps."""
    n = steps.height
    for topic in (*REQUIRED_TOPICS, "/truth/pose"):
        t = np.asarray(contents.log_times[topic][:n], dtype=np.int64)
        back = np.flatnonzero(np.diff(t) < 0)
        if back.size:
            i = int(back[0]) + 1
            raise TraceError(
                contents.label,
                f"{topic}: log times go backwards at message {i} ({int(t[i - 1])} -> {int(t[i])} ns)",
            )
    gaps = steps["dt_s"].to_numpy()
    jump = np.flatnonzero(gaps > MAX_STEP_GAP_S)
    if jump.size:
        i = int(jump[0])
        raise TraceError(
            contents.label,
            f"/nav/situation: the clock jumps {gaps[i] / 86400:.1f} days at step {i} "
            f"(more than {MAX_STEP_GAP_S:.0f} s between two steps)",
        )
    if contents.meta.kind != "robot":
        return  # grid runs command no speed
    speed = steps["commanded_speed_cm_s"].to_numpy()
    bad = np.flatnonzero(~(np.isfinite(speed) & (speed > 0)))
    if bad.size:
        i = int(bad[0])
        raise TraceError(
            contents.label,
            f"/nav/situation: message {i}: commanded_speed_cm_s is {float(speed[i])!r}, "
            "not a positive speed (cm/s)",
        )


_NUMERIC = ("commanded_speed_cm_s", "measured_speed_cm_s", "leg", "prior_arc")


def build_tables(
    contents: TraceContents,
) -> tuple[int, pl.DataFrame, pl.DataFrame, pl.DataFrame | None]:
    """(steps, steps table, beliefs table, truth table or None) of a read trace; TraceError
    naming the channel, message and field for any message that does not fit."""
    n = common_steps(contents)
    try:
        steps = steps_table(contents, n)
        wrong = [c for c in _NUMERIC if not steps[c].dtype.is_numeric()]
        if wrong:
            raise TypeError(f"column {wrong[0]} is {steps[wrong[0]].dtype}")
        beliefs = beliefs_table(contents, n)
        truth = truth_table(contents, n)
    except TraceError:
        raise
    except (
        KeyError,
        TypeError,
        ValueError,
        OverflowError,
        IndexError,
        pl.exceptions.PolarsError,
        pa.ArrowException,
        SchemaError,
    ) as exc:
        raise TraceError(
            contents.label,
            diagnose(contents, n)
            or f"malformed messages ({type(exc).__name__}: {_short(str(exc))})",
        ) from exc
    check_values(contents, steps)
    return n, steps, beliefs, truth


def checked_world(contents: TraceContents) -> tuple[str, str | None]:
    """(world hash, text to store) of a trace. The hash is computed from the attached text (a
    robot world's canonical hash, a grid map's SHA-256), never taken from the metadata: that
    only names the world when none is attached, and then it must be a hex hash. Raises
    TraceError for a malformed attachment or a hash that is not one."""
    meta, label = contents.meta, contents.label
    text = contents.world_text
    if text is None:
        if not WORLD_HASH.fullmatch(meta.world_hash):
            raise TraceError(
                label,
                f"metadata world_hash {_short(meta.world_hash, 40)!r} is not a hex hash "
                f"and no {WORLD_ATTACHMENT} is attached",
            )
        return meta.world_hash, None
    digest = hashlib.sha256(text.encode()).hexdigest()
    if meta.kind != "robot":
        return digest[:16], text
    if digest not in _ATTACHED:  # every trace of a world attaches the same text: parse it once
        _ATTACHED[digest] = _world_verdict(text)
    got = _ATTACHED[digest]
    if got.startswith("!"):
        raise TraceError(label, got[1:])
    return got, text


_ATTACHED: dict[str, str] = {}  # SHA-256 of an attached text -> its world hash, or "!" + fault


def _world_verdict(text: str) -> str:
    """The world hash of an attached robot world's text, or "!" and why it is not one."""
    try:
        load_yaml(text, f"attachment {WORLD_ATTACHMENT}", aliases=False)  # before parse_world
        return parse_world(text, f"attachment {WORLD_ATTACHMENT}").hash
    except WorldSpecError as exc:
        return f"!invalid world spec: {_short(str(exc), 200)}"
    except YamlError as exc:
        return f"!{_short(str(exc), 200)}"
    except (ValueError, TypeError, KeyError, AttributeError, IndexError) as exc:
        return (
            f"!attachment {WORLD_ATTACHMENT}: bad value ({type(exc).__name__}: {_short(str(exc))})"
        )


def store_world(dp: DataPaths, world_hash: str, text: str, kind: str) -> None:
    """Store an attached world under its hash: written when missing, rewritten when what is
    there does not give that hash (a store poisoned by older code, or edited by hand)."""
    path = dp.worlds / f"{world_hash}.yaml"
    data = text.encode()
    if path.exists():
        have = path.read_bytes()
        if have == data or _text_hash(have, kind) == world_hash:
            return
    write_atomic(path, data)


def _text_hash(data: bytes, kind: str) -> str | None:
    if kind != "robot":
        return hashlib.sha256(data).hexdigest()[:16]
    try:
        return parse_world(data.decode(), "stored world").hash
    except (WorldSpecError, UnicodeDecodeError, ValueError, TypeError):
        return None


def _check_noise(contents: TraceContents) -> None:
    if contents.meta.kind != "robot":
        return
    try:
        noise_from_json(orjson.dumps(contents.meta.noise).decode())
    except TraceError as exc:
        raise TraceError(contents.label, f"metadata sitcost.trace: {exc.fault}") from exc


def ingest_mcap(path: Path, dp: DataPaths, max_inflate: int = MAX_INFLATE) -> Manifest:
    """Ingest one MCAP trace into the dataset at dp; never raises for bad input.

    ``max_inflate``: bytes one compressed chunk may inflate to (a larger claim is rejected)."""
    trace = trace_id(path)
    shown = display_path(path, dp)
    clear(dp, trace)
    try:
        contents = read_trace(path, label=shown, max_inflate=max_inflate)
        n, steps, beliefs, truth = build_tables(contents)
        _check_noise(contents)
        world_hash, world_text = checked_world(contents)
    except (TraceError, SchemaError) as exc:
        return reject(dp, trace, shown, exc)
    except OSError:
        raise  # the machine's fault (disk, permissions), not the trace's
    except Exception as exc:  # the backstop: a fault of ours never escapes as a traceback
        return reject(dp, trace, shown, internal_fault(shown, "trace reader", exc))
    if world_text is not None:
        store_world(dp, world_hash, world_text, contents.meta.kind)
    lost = f"{shown}: {_lost(contents, n)}; {contents.partial}" if contents.partial else None
    return land(
        dp,
        trace,
        shown,
        Landing(
            steps,
            beliefs,
            truth,
            traces_row(contents, n, truth is not None, world_hash),
            lost,
            contents.partial or contents.note,
        ),
    )


def _lost(contents: TraceContents, n: int) -> str:
    """What a salvaged trace lost: steps out of those its metadata claims, when it says."""
    claimed = contents.meta.extra.get("n_steps", "")
    if claimed.isdigit() and int(claimed) >= n:
        return f"salvaged {n} of {int(claimed)} steps (lost {int(claimed) - n})"
    return f"salvaged {n} steps (the rest of the file is lost)"
