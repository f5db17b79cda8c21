"""A bag's traversal events from one path over its arc-position model (model/arcs.py).

The clouds of the bag's steps (its AMCL updates; a bag with only ``/amcl_pose`` gives each
update one particle at its mean) and the odometry between them are decoded into a single path
(decode.py); its complete traversals get the instants the robot left the start node and
reached the end node (track.py), and become rows of the events table: weight = time on the
arc x nominal speed / length, the situation at the traversal's midpoint in local time, the
prior arc the one driven before. Every event has support 1 (one path) and blame ``none``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.formats.rosbag import BagContents
from pipeline.model import clock
from pipeline.model.arcs import ArcModel, arc_model
from pipeline.model.world import World
from pipeline.stages.recover import track
from pipeline.stages.recover.decode import decode
from pipeline.stages.recover.health import moving_intervals, trace_health
from pipeline.stages.recover.route import RouteFeedback, agreement, step_mask

MOVING_M_S = 0.05  # odometry speeds above this count as moving


def _cloud(contents: BagContents, n: int) -> tuple[np.ndarray, ...]:
    """(offsets, x, y, yaw, weight) of the first n updates."""
    c = contents.clouds
    if c is not None:
        m = int(c.offsets[n])
        return c.offsets[: n + 1], c.x[:m], c.y[:m], c.yaw[:m], c.weight[:m]
    a = contents.amcl
    assert a is not None
    return (
        np.arange(n + 1),
        a.cols["x"][:n],
        a.cols["y"][:n],
        a.cols["yaw"][:n],
        np.ones(n),
    )


def top_speed(contents: BagContents, nominal_m_s: float) -> float:
    """The robot's top speed, m/s: the nominal speed or the fastest command, if faster."""
    cv = contents.cmd_vel
    fastest = float(np.abs(cv.cols["vx"]).max()) if cv is not None and len(cv) else 0.0
    return max(nominal_m_s, fastest)


@dataclass(frozen=True)
class Charged:
    """A traversal as the events table takes it: its times and what it is charged."""

    kind: str
    arc: int  # world arc id
    entry_step: int
    exit_step: int
    entry_ns: int
    exit_ns: int
    time_s: float
    prior_arc: int
    blame: str


def recover_bag(
    contents: BagContents,
    steps: pl.DataFrame,
    world: World,
    tz: str,
    am: ArcModel | None = None,
    feedback: RouteFeedback | None = None,
    use_route: bool = False,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The events (schema ``events``) and the health row (schema ``health``) of one bag whose
    steps (schema ``steps``) ingest wrote; ``feedback``: the route server's, if the bag has it
    (its agreement goes to the health row), taken as evidence where ``use_route``."""
    am = am or arc_model(world)
    t = steps["t_ns"].to_numpy().astype(np.int64)
    n = t.size
    off, x, y, yaw, w = _cloud(contents, n)
    od = contents.odom
    assert od is not None
    t_od = od.stamp.astype(np.int64)
    o_od = track.odometry_distance(t_od, od.cols["x"], od.cols["y"], od.cols.get("vx"))
    o_step = np.interp(t.astype(np.float64), t_od.astype(np.float64), o_od)
    delta = np.r_[0.0, np.diff(o_step)]
    mask = step_mask(am, world, feedback, t) if use_route and feedback is not None else None
    path = decode(am, off, x, y, yaw, w, delta, mask)
    els, p = track.walk(am, path, delta)
    means = track.local_means(am, path, off, x, y, w)
    node_o = track.crossings(am, els, p, o_step, delta, means)
    drives = track.drives(am, els, node_o, t, t_od, o_od)
    speed = steps["commanded_speed_cm_s"].to_numpy()
    charged = [
        Charged(
            "traversal",
            int(am.arc_ids[d.arc]),
            d.entry_step,
            d.exit_step,
            d.entry_ns,
            d.exit_ns,
            (d.exit_ns - d.entry_ns) / 1e9,
            int(am.arc_ids[drives[i - 1].arc]) if i else -1,
            "none",
        )
        for i, d in enumerate(drives)
    ]
    events = _events(charged, steps, world, tz)
    dt = np.diff(t_od) / 1e9
    v = np.r_[0.0, np.diff(o_od) / np.where(dt > 0, dt, np.inf)]
    lo, hi = moving_intervals(t_od, v > MOVING_M_S)
    health = trace_health(
        "arcs+route" if mask is not None else "arcs",
        events,
        world.arcs,
        top_speed(contents, float(np.max(speed)) / 100.0),
        lo,
        hi,
        agreement(events, world, feedback),
    )
    return events, health


def _events(charged: list[Charged], steps: pl.DataFrame, world: World, tz: str) -> pl.DataFrame:
    mids = np.array([(c.entry_ns + c.exit_ns) // 2 for c in charged], dtype=np.int64)
    local = clock.local_fields(mids, tz)
    speed = steps["commanded_speed_cm_s"].to_numpy()
    goal = steps["goal"].to_list()
    v = [float(np.mean(speed[c.entry_step : c.exit_step + 1])) for c in charged]
    length = [world.arcs[c.arc].length for c in charged]
    df = pl.DataFrame(
        {
            "event": np.arange(len(charged), dtype=np.int32),
            "kind": [c.kind for c in charged],
            "arc": np.array([c.arc for c in charged], dtype=np.int32),
            "weight": [
                c.time_s * vv / (L * 100.0) for c, vv, L in zip(charged, v, length, strict=True)
            ],
            "entry_step": [c.entry_step for c in charged],
            "exit_step": [c.exit_step for c in charged],
            "entry_ns": [c.entry_ns for c in charged],
            "exit_ns": [c.exit_ns for c in charged],
            "duration_s": [c.time_s for c in charged],
            "ct_s": local["time_of_day_s"],
            "speed_cm_s": v,
            "prior_arc": [c.prior_arc for c in charged],
            "goal": [goal[c.entry_step] for c in charged],
            "year": local["year"],
            "month": local["month"],
            "date": local["date"],
            "day_of_week": local["day_of_week"],
            "support": np.ones(len(charged), dtype=np.int32),
            "support_share": np.ones(len(charged)),
            "blame": [c.blame for c in charged],
        },
        schema_overrides={
            "kind": pl.String,
            "goal": pl.String,
            "blame": pl.String,
            "entry_step": pl.Int32,
            "exit_step": pl.Int32,
            "entry_ns": pl.Int64,
            "exit_ns": pl.Int64,
            "weight": pl.Float64,
            "duration_s": pl.Float64,
            "speed_cm_s": pl.Float64,
            "prior_arc": pl.Int32,
        },
    )
    out = pl.from_arrow(tables.conform("events", df))
    assert isinstance(out, pl.DataFrame)
    return out
