"""Ingest of ROS 2 bags: one Nav2 bag -> the same steps, beliefs, truth and traces partitions
that native traces give, so that every later stage runs unchanged.

- Steps are AMCL's updates (particle clouds, else ``/amcl_pose``), at their header stamps (UTC).
- Belief of a step: the cloud's particle weights summed per Markov state (nearest cell x nearest
  heading), else a Gaussian over states from the amcl_pose covariance; logged sparse with the
  native contract (states >= 1e-4, at least the top one, renormalised, 6 decimals).
- Action of a step: from the odometry increment since the previous step. The world's actions
  are discrete (forward one cell, turn 90 degrees, stop): distance and heading are accumulated
  and an action is emitted each time a cell boundary or a 45-degree boundary is crossed (turns
  first, one action per step, the rest carried over); otherwise the step is a stop (no motion).
  Steps carry no sonar observation (-1): the Viterbi stage then takes the belief as evidence.
- Situation: local time of day and day of week in the world's time zone (model/clock.py),
  the nominal speed (configured, else the median commanded speed while moving: never the time
  average of cmd_vel, whose zeros while waiting are the cost to learn), the goal (the latest
  goal: a NavigateToPose or route action goal where recorded, else ``/goal_pose``; its graph
  node, or the node nearest its pose; each goal starts a leg), and the prior arc (the last arc between two
  nodes that the belief's most likely state reached in turn).
A bag whose clock jumps (stamps going back, odometry silent too long) is salvaged up to the
jump; anything that cannot be read is rejected with a one-line reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson
import polars as pl
import pyarrow as pa

from pipeline.core import paths
from pipeline.core.atomic import write_atomic
from pipeline.core.errors import SchemaError, SitcostError, TraceError
from pipeline.core.manifest import Manifest
from pipeline.core.paths import DataPaths
from pipeline.formats.rosbag import MIN_UTC_NS, BagConfig, BagContents, load_config, read_bag
from pipeline.model import clock
from pipeline.model.pomdp import FORWARD, LEFT, RIGHT, STOP, Model, compile_world
from pipeline.model.poses import nearest_heading, state_pose
from pipeline.model.world import Noise, World, load_world
from pipeline.stages.ingest.bag_beliefs import cloud_beliefs, gaussian_beliefs
from pipeline.stages.ingest.common import (
    WORLD_HASH,
    WORLD_NAME,
    Landing,
    clear,
    display_path,
    internal_fault,
    land,
    reject,
    trace_id,
)

MOVING_M_S = 0.05  # commanded speeds above this count as moving
MIN_MOVE_M = 0.1  # soft actions: a step that translates less is not a forward move


def bag_world(contents: BagContents, cfg: BagConfig, stored: Path | None = None) -> World:
    """The bag's world: the dataset's config names it (a name or a path), else the bag's custom
    data, by name (datasets/worlds/) or by hash (a world stored under ``stored``), never a path.
    """
    ref: str | Path | None = cfg.world
    if not ref:
        ref = _logged_world(contents, cfg, stored)
    try:
        world = load_world(ref)
    except SitcostError as exc:
        raise TraceError(contents.label, f"world {ref!r}: {exc}") from exc
    want = contents.custom.get("sitcost.world_hash")
    if want and want != world.hash:
        raise TraceError(
            contents.label,
            f"recorded on world {ref!r} with hash {want}, but that world now hashes {world.hash}",
        )
    return world


def _logged_world(contents: BagContents, cfg: BagConfig, stored: Path | None) -> str | Path:
    """The world a bag's custom data names: a world name, or the hash of a stored world."""
    ref = contents.custom.get("sitcost.world", "")
    if not ref:
        raise TraceError(
            contents.label,
            f"no world for this bag: name the site's world in {cfg.origin} (world: <name>)",
        )
    if not WORLD_NAME.fullmatch(ref):
        raise TraceError(
            contents.label,
            f"custom_data sitcost.world {ref[:60]!r} is not a world name (a log names its world, "
            f"never a path to open): name the site's world in {cfg.origin}",
        )
    if (paths.WORLDS / f"{ref}.yaml").is_file() or stored is None:
        return ref
    by_hash = stored / f"{ref}.yaml"
    return by_hash if WORLD_HASH.fullmatch(ref) and by_hash.is_file() else ref


def _seconds(ns: int) -> str:
    """A time difference for a reason: in s to the ms, in ns where that would read 0.000 s."""
    return f"{ns / 1e9:.3f} s" if abs(ns) >= 1_000_000 else f"{ns} ns"


def step_times(contents: BagContents, cfg: BagConfig) -> tuple[np.ndarray, str | None]:
    """AMCL's update stamps (n,) int64 up to any clock jump, and why they stop early (or None)."""
    src = contents.clouds if contents.clouds is not None else contents.amcl
    if src is None:
        raise TraceError(contents.label, "no AMCL update")
    what = cfg.topics["particle_cloud" if contents.clouds is not None else "amcl_pose"]
    t = src.stamp
    if t.size and t[0] < MIN_UTC_NS:
        raise TraceError(
            contents.label,
            f"{what} stamps start at {t[0] / 1e9:.0f} s since 1970: not UTC (simulated time?)",
        )
    end, why = t.size, None
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        end = int(back[0]) + 1
        why = f"clock jump: {what} stamp goes back by {_seconds(int(t[end - 1] - t[end]))}"
    od = contents.odom
    if od is not None and od.stamp.size > 1:
        d = np.diff(od.stamp)
        bad = np.flatnonzero(d > cfg.max_gap_s * 1e9)  # sorted, each stamp once: no step back
        if bad.size:
            at = int(od.stamp[bad[0]])
            cut = int(np.searchsorted(t, at, side="right"))
            if cut < end:
                end = cut
                why = (
                    f"clock jump: odometry stamps skip {_seconds(int(d[bad[0]]))} "
                    f"(more than max_gap_s = {cfg.max_gap_s:g} s)"
                )
    return t[:end], why


def _at(stamp: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.asarray(np.interp(t.astype(np.float64), stamp.astype(np.float64), values))


def _odometry_at(contents: BagContents, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Odometry at the step times: distance moved since the previous step (n,) m (0 at step 0)
    and the yaw change since step 0 (n,) rad (unwrapped)."""
    od = contents.odom
    assert od is not None
    x = _at(od.stamp, od.cols["x"], t)
    y = _at(od.stamp, od.cols["y"], t)
    yaw = _at(od.stamp, np.unwrap(od.cols["yaw"]), t)
    return np.r_[0.0, np.hypot(np.diff(x), np.diff(y))], yaw - yaw[0]


def _turns(model: Model, modes: np.ndarray, map_yaw: np.ndarray) -> np.ndarray:
    """Per step the turns (signed count, + = left) the odometry's rotation makes in the cell of
    the belief's most likely state: the heading of that cell nearest the robot's yaw moves on
    by so many of the cell's (graph-relative) headings. A step into another cell turns nothing:
    a forward move arrives facing its own heading."""
    cells = model.state_cell[modes]
    nh = np.diff(model.cell_state_ptr)[cells]
    out = np.zeros(modes.size, dtype=np.int64)
    same = np.r_[False, cells[1:] == cells[:-1]]
    k = np.flatnonzero(same)
    if k.size:
        h_now = nearest_heading(model, cells[k], map_yaw[k])
        h_before = nearest_heading(model, cells[k], map_yaw[k - 1])
        d = (h_now - h_before) % nh[k]
        out[k] = np.where(2 * d <= nh[k], d, d - nh[k])
    return out


def discrete_actions(
    model: Model,
    contents: BagContents,
    t: np.ndarray,
    modes: np.ndarray,
    start_yaw: float,
    mode: str,
    start_phase: float = 0.0,
) -> tuple[np.ndarray, float]:
    """Actions (n,) int8 from odometry increments, and the advance probability of a forward.

    Turns (``_turns``) come first, one action per step, the rest carried over. Forward moves:
    ``soft`` emits one at every step that translates at least MIN_MOVE_M and returns q = the
    median such step length (m, a cell being about a metre), so the motion model advances a cell
    with probability q and the evidence decides where the boundary falls; ``cells`` accumulates
    distance from ``start_phase`` past the start cell's centre and emits one per metre (q = 1;
    its phase drifts with odometry's scale error).
    """
    dist, dyaw = _odometry_at(contents, t)
    turns_at = _turns(model, modes, start_yaw + dyaw)
    out = np.full(t.size, STOP, dtype=np.int8)
    acc = 0.5 + start_phase
    turns = forwards = 0
    for k in range(1, t.size):
        turns += int(turns_at[k])
        if mode == "cells":
            acc += float(dist[k])
            while acc >= 1.0:
                forwards += 1
                acc -= 1.0
        elif dist[k] >= MIN_MOVE_M:
            forwards = 1
        if turns > 0:
            out[k], turns = LEFT, turns - 1
        elif turns < 0:
            out[k], turns = RIGHT, turns + 1
        elif forwards > 0:
            out[k], forwards = FORWARD, forwards - 1
        if mode == "soft":
            forwards = 0
    if mode == "cells":
        return out, 1.0
    moved = dist[1:][out[1:] == FORWARD]
    q = float(np.clip(np.round(np.median(moved), 2), 0.05, 0.95)) if moved.size else 0.25
    return out, q


def nominal_speed_cm_s(contents: BagContents, cfg: BagConfig) -> tuple[float, str]:
    """The robot's nominal moving speed, cm/s, and where it came from."""
    if cfg.nominal_speed_m_s is not None:
        return cfg.nominal_speed_m_s * 100.0, "configured"
    cv = contents.cmd_vel
    if cv is None:
        raise TraceError(
            contents.label,
            f"lacks {cfg.topics['cmd_vel']} and no nominal_speed_m_s is configured",
        )
    v = np.abs(cv.cols["vx"])
    moving = v[v > MOVING_M_S]
    if moving.size == 0:
        raise TraceError(contents.label, f"{cfg.topics['cmd_vel']} never commands motion")
    return float(np.round(np.median(moving) * 100.0, 3)), "median commanded speed while moving"


def goal_nodes(
    world: World, x: np.ndarray, y: np.ndarray, node: np.ndarray, label: str
) -> list[str]:
    """Each goal's world node: a route goal's graph node (its nav2 id, or an alias merged into
    a node), else the node nearest the goal pose."""
    ids = sorted(world.nodes)
    nxy = np.array([(world.nodes[i].x, world.nodes[i].y) for i in ids], dtype=np.float64)
    by_nav2 = {
        int(i): n.id
        for n in world.nodes.values()
        if n.nav2_id >= 0
        for i in (n.nav2_id, *n.aliases)
    }
    out = []
    for gx, gy, g in zip(x.tolist(), y.tolist(), node.tolist(), strict=True):
        if g >= 0:
            if int(g) not in by_nav2:
                raise TraceError(label, f"route goal names graph node {int(g)}, not in the world")
            out.append(by_nav2[int(g)])
        else:
            out.append(ids[int(np.argmin(np.hypot(nxy[:, 0] - gx, nxy[:, 1] - gy)))])
    return out


def prior_arcs(model: Model, modes: np.ndarray) -> np.ndarray:
    """Per step the last arc whose two end nodes the most likely state reached in turn, -1."""
    arc_of = {frozenset((a.u, a.v)): a.id for a in model.world.arcs.values()}
    node = model.cell_node[model.state_cell[modes]]
    out = np.full(modes.size, -1, dtype=np.int32)
    last, prior = -1, -1
    for k in range(modes.size):
        nd = int(node[k])
        if nd >= 0 and nd != last:
            if last >= 0:
                prior = arc_of.get(frozenset((model.node_ids[last], model.node_ids[nd])), prior)
            last = nd
        out[k] = prior
    return out


def bag_tables(
    contents: BagContents, cfg: BagConfig, world: World
) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame | None, dict[str, object], str | None]:
    """steps, beliefs, truth (or None), trace info and why the bag was cut short (or None)."""
    label = contents.label
    if contents.odom is None:
        raise TraceError(
            label,
            f"no odometry: {cfg.topics['odom']} and {cfg.topics['tf']} hold no odom -> base motion",
        )
    t, cut = step_times(contents, cfg)
    n = int(t.size)
    if n < 2:
        raise TraceError(label, cut or "fewer than 2 AMCL updates")
    model = compile_world(world)
    beliefs = (
        cloud_beliefs(model, contents, n)
        if contents.clouds is not None
        else gaussian_beliefs(model, contents, n)
    )
    top = beliefs.sort(["step", "prob", "state"], descending=[False, True, False]).unique(
        "step", keep="first", maintain_order=True
    )
    modes = top["state"].to_numpy().astype(np.int64)
    # the phase of the start cell: AMCL's pose at step 0 relative to the mode's cell centre
    if contents.clouds is not None:
        c = contents.clouds
        lo, hi = int(c.offsets[0]), int(c.offsets[1])
        w = c.weight[lo:hi] / max(float(c.weight[lo:hi].sum()), 1e-12)
        px, py = float(w @ c.x[lo:hi]), float(w @ c.y[lo:hi])
        pyaw = float(np.arctan2(w @ np.sin(c.yaw[lo:hi]), w @ np.cos(c.yaw[lo:hi])))
    else:
        a = contents.amcl
        assert a is not None
        px, py, pyaw = (float(a.cols[k][0]) for k in ("x", "y", "yaw"))
    cx, cy, h0 = (float(v[0]) for v in state_pose(model, modes[:1]))
    phase = float(np.clip((px - cx) * np.cos(h0) + (py - cy) * np.sin(h0), -0.49, 0.49))
    actions, q = discrete_actions(model, contents, t, modes, pyaw, cfg.actions, phase)
    if cfg.actions == "soft":
        n0 = world.noise
        model = compile_world(world, Noise(n0.sensor_false, (1.0 - q, q, 0.0), n0.turn_fail))
    speed, speed_from = nominal_speed_cm_s(contents, cfg)
    od = contents.odom
    measured = np.abs(_at(od.stamp, od.cols["vx"], t)) * 100.0
    if contents.goals is not None and len(contents.goals):
        gl = contents.goals
        goal_node = goal_nodes(world, gl.cols["x"], gl.cols["y"], gl.cols["node"], label)
        gi = np.searchsorted(gl.stamp, t, side="right") - 1
        goal = [str(goal_node[i]) if i >= 0 else "" for i in gi]
        leg = np.maximum(gi, 0)
    else:
        goal, leg = [""] * n, np.zeros(n, dtype=np.int64)
    local = clock.local_fields(t, world.timezone)
    steps = pl.DataFrame(
        {
            "step": np.arange(n, dtype=np.int32),
            "t_ns": t,
            "dt_s": np.diff(t, prepend=t[0]) / 1e9,
            "action": actions,
            "observation": np.full(n, -1, dtype=np.int8),
            "commanded_speed_cm_s": np.full(n, speed, dtype=np.float32),
            "measured_speed_cm_s": measured.astype(np.float32),
            "goal": goal,
            "leg": leg.astype(np.int16),
            "prior_arc": prior_arcs(model, modes),
            "route": pl.Series(
                "route", pa.array([[] for _ in range(n)], type=pa.list_(pa.int32()))
            ),
            "time_of_day_s": local["time_of_day_s"],
            "day_of_week": local["day_of_week"],
            "window": [""] * n,
            "extra": [""] * n,
        }
    )
    truth = None
    tr = contents.truth
    if tr is not None and len(tr):
        j = np.searchsorted(tr.stamp, t, side="right") - 1
        if (j >= 0).all():
            s = tr.cols["state"][j].astype(np.int64)
            if s.min() < 0 or s.max() >= model.n_states:
                raise TraceError(label, f"{cfg.topics['truth']}: state out of range")
            truth = pl.DataFrame(
                {
                    "step": np.arange(n, dtype=np.int32),
                    "state": s.astype(np.int32),
                    "cell": model.state_cell[s].astype(np.int32),
                    "heading": model.state_heading[s].astype(np.int8),
                    "slowdown": tr.cols["slowdown"][j].astype(np.float32),
                }
            )
    info: dict[str, object] = {
        "model": model,
        "start_ns": int(t[0]),
        "speed_cm_s": speed,
        "speed_from": speed_from,
        "belief_from": "particle_cloud" if contents.clouds is not None else "amcl_pose",
    }
    return steps, beliefs, truth, info, cut


def ingest_bag(path: Path, dp: DataPaths) -> Manifest:
    """Ingest one bag (rosbag2 folder or bare ROS 2 MCAP) into the dataset at dp; never raises
    for bad input (the reason goes to the rejects table)."""
    path = Path(path)
    trace = trace_id(path)
    shown = display_path(path, dp)
    clear(dp, trace)
    contents: BagContents | None = None
    try:
        cfg = load_config(dp.root)
        contents = read_bag(path, cfg, label=shown)
        world = bag_world(contents, cfg, dp.worlds)
        steps, beliefs, truth, info, cut = bag_tables(contents, cfg, world)
    except TraceError as exc:
        if contents is not None and contents.dropped:  # what the value checks dropped, too
            exc = TraceError(exc.path, f"{exc.fault} ({'; '.join(contents.dropped)})")
        return reject(dp, trace, shown, exc)
    except SchemaError as exc:
        return reject(dp, trace, shown, exc)
    except OSError:
        raise  # the machine's fault (disk, permissions), not the bag's
    except Exception as exc:  # the backstop: a fault of ours never escapes as a traceback
        return reject(dp, trace, shown, internal_fault(shown, "bag reader", exc))
    partial = "; ".join(p for p in (contents.partial, cut, *contents.dropped) if p) or None
    model = info["model"]
    assert isinstance(model, Model)
    world_file = dp.worlds / f"{world.hash}.yaml"
    if not world_file.exists():
        write_atomic(world_file, world.source.encode())
    row = traces_row(path, shown, contents, cfg, world, model, steps.height, truth, info, partial)
    lost = f"{shown}: salvaged {steps.height} steps; {partial}" if partial else None
    return land(dp, trace, shown, Landing(steps, beliefs, truth, row, lost, partial or ""))


def traces_row(
    path: Path,
    shown: str,
    contents: BagContents,
    cfg: BagConfig,
    world: World,
    model: Model,
    n: int,
    truth: pl.DataFrame | None,
    info: dict[str, object],
    partial: str | None,
) -> pl.DataFrame:
    """The bag's row of the traces table (its meta: the bag's custom data and how it was read)."""
    noise = {
        "sensor_false": model.noise.sensor_false,
        "advance": list(model.noise.advance),
        "turn_fail": model.noise.turn_fail,
    }
    meta = {
        **contents.custom,
        "format": "rosbag2" if path.is_dir() else "ros2-mcap",
        "topics": orjson.dumps(dict(sorted(contents.topics.items()))).decode(),
        "messages": str(contents.messages),
        "timezone": world.timezone,
        "nominal_speed_cm_s": repr(info["speed_cm_s"]),
        "nominal_speed_from": str(info["speed_from"]),
        "belief_from": str(info["belief_from"]),
        "actions": cfg.actions,
        "evidence": cfg.evidence,
    }
    seed = contents.custom.get("sitcost.seed", "0")
    return pl.DataFrame(
        {
            "file": [shown],
            "kind": ["robot"],
            "world": [world.name],
            "world_hash": [world.hash],
            "model_hash": [model.hash],
            "seed": [int(seed) if seed.isdigit() else 0],
            "start_ns": [info["start_ns"]],
            "n_steps": [n],
            "partial": [partial is not None],
            "partial_reason": [partial or ""],
            "has_truth": [truth is not None],
            "noise": [orjson.dumps(noise, option=orjson.OPT_SORT_KEYS).decode()],
            "meta": [orjson.dumps(meta, option=orjson.OPT_SORT_KEYS).decode()],
        }
    )
