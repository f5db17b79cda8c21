"""Grid episodes as MCAP execution traces, with the robot's trace conventions (pipeline.formats.trace).

The agent knows its cell, so the belief of step k is one state (the cell index r * W + c) at
probability 1; truth is the same cell. Step k carries the action that led to it (step 0:
``wait``), the observation of time k and the belief after it, like the robot's traces. The
situation features are the step, K and the map (``extra``); the robot-only fields get neutral
values (speeds 0, leg 0, no route, prior arc -1). Grid traces run on a nominal clock: step k at
``GRID_START`` + k seconds, so that files are byte-identical across runs.

The robot's Action and Observation schemas (``schemas/mcap/``) have no grid form yet: writing
is refused with a SchemaError naming the schema until they accept the messages of
``step_messages`` (see ``schema_faults``); nothing off-schema is ever written.
"""

from __future__ import annotations

import hashlib
from datetime import datetime, timedelta
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import orjson

from pipeline.core.errors import SchemaError
from pipeline.formats.trace import TOPICS, TraceMeta, TraceWriter, schema_text
from pipeline.grid.env import ACTION_NAMES, WAIT, GridEnv, Instance, Observation
from pipeline.grid.maps import GridMap
from pipeline.grid.planners import GridPlanner
from pipeline.grid.protocol import run_episode

GRID_START = datetime(2000, 1, 1)
STEP_NS = 1_000_000_000
EPOCH = datetime(1970, 1, 1)

Messages = list[tuple[str, dict[str, Any]]]


def trace_name(instance: Instance, planner: str) -> str:
    """A grid trace's id: ``grid-<map>-s<seed>-k<K>-<planner>``."""
    return f"grid-{instance.map.name}-s{instance.seed}-k{instance.k}-{planner}"


def map_text(grid: GridMap) -> str:
    """The map as a one-entry YAML document of the scaled-maps form (``name: |-`` rows)."""
    rows = ["".join("#" if b else "." for b in row) for row in grid.blocked]
    return f"{grid.name}: |-\n" + "".join(f"  {r}\n" for r in rows)


def map_hash(grid: GridMap) -> str:
    """SHA-256 (first 16 hex digits) of the map's text."""
    return hashlib.sha256(map_text(grid).encode()).hexdigest()[:16]


def window_rows(window: np.ndarray) -> list[str]:
    """The observation window as rows of ``.`` (free) and ``#`` (blocked), row 0 = north."""
    return ["".join("#" if b else "." for b in row) for row in window]


def step_messages(
    step: int, obs: Observation, previous_action: int, instance: Instance, width: int
) -> Messages:
    """The messages of one step, in channel order."""
    r, c = obs.pos
    cell = r * width + c
    when = GRID_START + timedelta(seconds=step)
    return [
        ("/nav/belief", {"step": step, "states": [cell], "probs": [1.0]}),
        ("/nav/action", {"step": step, "action": ACTION_NAMES[previous_action]}),
        (
            "/nav/observation",
            {
                "step": step,
                "window": window_rows(obs.window),
                "pos": [r, c],
                "goal": [obs.goal[0], obs.goal[1]],
            },
        ),
        (
            "/nav/situation",
            {
                "step": step,
                "time": when.isoformat(),
                "commanded_speed_cm_s": 0.0,
                "measured_speed_cm_s": 0.0,
                "goal": f"{obs.goal[0]},{obs.goal[1]}",
                "leg": 0,
                "route": [],
                "prior_arc": -1,
                "extra": {"step": step, "K": instance.k, "map": instance.map.name},
            },
        ),
        (
            "/truth/pose",
            {"step": step, "state": cell, "cell": cell, "heading": 0, "x": c, "y": r},
        ),
    ]


@cache
def _validator(topic: str) -> jsonschema.protocols.Validator:
    """The topic's schema validator, built once (building it is most of validating)."""
    schema = orjson.loads(schema_text(TOPICS[topic]))
    cls = jsonschema.validators.validator_for(schema)
    return cls(schema)


def schema_faults(messages: Messages) -> list[str]:
    """Why the declared schemas reject these messages: one line per topic, empty if none."""
    faults = []
    for topic, msg in messages:
        err = jsonschema.exceptions.best_match(_validator(topic).iter_errors(msg))
        if err is not None:
            where = "/".join(str(p) for p in err.absolute_path) or "(message)"
            faults.append(f"schemas/mcap/{TOPICS[topic]}.json rejects {topic} at {where}: "
                          f"{err.message}")  # fmt: skip
    return faults


class TraceRecorder:
    """A protocol step observer that collects one episode's messages (``run_episode``)."""

    def __init__(self, instance: Instance) -> None:
        self.instance = instance
        self.messages: list[tuple[int, Messages]] = []
        self.previous = WAIT
        self.horizon = 0

    def __call__(self, env: GridEnv, obs: Observation, action: int, planner: GridPlanner) -> None:
        step = len(self.messages)
        width = env.shape[1]
        self.horizon = env.horizon
        self.messages.append((step, step_messages(step, obs, self.previous, self.instance, width)))
        self.previous = action if action >= 0 else WAIT


def write_trace(path: Path, recorder: TraceRecorder, planner: str, row: dict[str, Any]) -> Path:
    """Write the recorded episode to ``path`` (atomic); SchemaError if a schema rejects it."""
    first: dict[str, str] = {}  # the first fault of each schema is enough to say what is wrong
    for _, msgs in recorder.messages:
        for fault in schema_faults(msgs):
            first.setdefault(fault.split(" rejects ")[0], fault)
    faults = sorted(first.values())
    if faults:
        raise SchemaError(f"{path}: grid trace not written: " + "; ".join(faults))
    inst = recorder.instance
    start_ns = ((GRID_START - EPOCH) // timedelta(microseconds=1)) * 1000
    meta = TraceMeta(
        trace=path.stem, kind="grid", world=inst.map.name, world_hash=map_hash(inst.map),
        model_hash=planner, seed=inst.seed, start_ns=start_ns, noise={},
        extra={"K": str(inst.k), "planner": planner, "success": str(row["success"]).lower(),
               "n_steps": str(row["steps"]), "horizon": str(recorder.horizon)},
    )  # fmt: skip
    with TraceWriter(path, meta, map_text(inst.map)) as w:
        for step, msgs in recorder.messages:
            for topic, msg in msgs:
                w.message(topic, start_ns + step * STEP_NS, msg)
    return path


def record_episode(instance: Instance, planner: str, out_dir: Path, **kw: Any) -> Path:
    """Play one episode and write it as ``<out_dir>/<trace_name>.mcap``."""
    recorder = TraceRecorder(instance)
    row = run_episode(instance, planner, observer=recorder, **kw)
    return write_trace(out_dir / f"{trace_name(instance, planner)}.mcap", recorder, planner, row)
