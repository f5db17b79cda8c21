"""The glue that runs the arc recovery on one bag, and the health of a trace from its steps."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import polars as pl

from pipeline.formats.rosbag import BagConfig, load_config, read_bag
from pipeline.model.arcs import ArcModel, arc_model
from pipeline.model.world import World
from pipeline.stages.recover.events import recover_bag
from pipeline.stages.recover.health import moving_intervals, trace_health
from pipeline.stages.recover.route import has_feedback, read_feedback

MOVING_CM_S = 5.0  # a step whose measured speed is above this is moving

_MODELS: dict[str, ArcModel] = {}


@cache
def _config(root: Path) -> BagConfig:
    """The dataset's bag config, read once per process (a stage's key holds its inputs)."""
    return load_config(root)


def arc_model_of(world: World) -> ArcModel:
    """The arc model of a world, built once per process."""
    got = _MODELS.get(world.hash)
    if got is None:
        got = _MODELS[world.hash] = arc_model(world)
    return got


def bag_events(
    bag: Path, root: Path, steps: pl.DataFrame, world: World, tz: str, method: str = "arcs"
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Events and health of one bag (re-read from ``bag`` with the dataset's config);
    ``method`` arcs, or route (the route server's feedback as evidence too)."""
    contents = read_bag(bag, _config(root), label=str(bag))
    fb = read_feedback(bag) if has_feedback(contents.topics) else None
    return recover_bag(contents, steps, world, tz, arc_model_of(world), fb, method == "route")


def cells_health(
    world: World, events: pl.DataFrame, steps: pl.DataFrame, method: str
) -> pl.DataFrame:
    """The health row of a trace from its steps alone (measured speed per step)."""
    t = steps["t_ns"].to_numpy().astype(np.int64)
    moving = steps["measured_speed_cm_s"].to_numpy() > MOVING_CM_S
    lo, hi = moving_intervals(t, moving)
    top = float(steps["commanded_speed_cm_s"].max() or 0.0) / 100.0  # type: ignore[arg-type]
    return trace_health(method, events, world.arcs, top, lo, hi)
