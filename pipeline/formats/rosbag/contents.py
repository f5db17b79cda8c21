"""What ingest uses from one bag: per role, its decoded rows as timed series (sorted by stamp,
repeated stamps kept once) and the particle clouds, with the messages the value checks drop."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core.errors import TraceError
from pipeline.formats.rosbag import values
from pipeline.formats.rosbag.cdr import checked_yaws
from pipeline.formats.rosbag.config import GOAL_ROLES, BagConfig
from pipeline.formats.rosbag.decoders import Collect

# The roles whose stamps time the steps and the motion: a repeated stamp is the same sample
_ONCE = ("amcl_pose", "odom", "tf")
_BATCH = 256  # clouds made columns at a time


@dataclass
class Series:
    """Timed samples of one role: ``stamp`` (n,) int64 UTC ns (header stamps) and columns."""

    stamp: np.ndarray
    cols: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp.size)

    def take(self, keep: np.ndarray) -> Series | None:
        """The rows where ``keep``; None when none is left."""
        if keep.all():
            return self
        if not keep.any():
            return None
        return Series(self.stamp[keep], {k: v[keep] for k, v in self.cols.items()})


@dataclass
class Clouds:
    """Particle clouds: per message ``stamp`` (n,) and ``offsets`` (n + 1,) into the particle
    arrays ``x``, ``y``, ``yaw`` (rad) and ``weight``, each (m,) float64."""

    stamp: np.ndarray
    offsets: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp.size)


@dataclass
class BagContents:
    """Everything ingest uses from one bag."""

    path: Path
    label: str
    topics: dict[str, str]  # every topic of the bag -> its type
    custom: dict[str, str]  # rosbag2 custom_data (the simulator names its world there)
    clouds: Clouds | None
    amcl: Series | None  # x, y, yaw, cov (n, 36)
    odom: Series | None  # x, y, yaw, vx (from /odom, else /tf odom -> base)
    cmd_vel: Series | None  # vx, wz (log times where the message has no header)
    goals: Series | None  # x, y, yaw, node (a route goal's graph node id; else -1, x/y the pose)
    truth: Series | None  # state, cell, heading, slowdown
    messages: int  # messages decoded
    partial: str | None = None
    dropped: tuple[str, ...] = ()  # per topic, the messages the value checks dropped and why


def build_contents(
    path: Path,
    name: str,
    topics: dict[str, str],
    custom: dict[str, str],
    out: Collect,
    n_msgs: int,
    partial: str | None,
    cfg: BagConfig,
) -> BagContents:
    """The bag's contents from its decoded rows; TraceError when no AMCL update is usable."""
    notes: list[str] = []

    def checked(role: str, s: Series | None, keep: Any, why: str = "") -> Series | None:
        if s is None:
            return None
        ok = np.asarray(keep(s), dtype=bool)
        note = values.dropped_note(cfg.topics[role], s.stamp, ok, *([why] if why else []))
        if note:
            notes.append(note)
        return s.take(ok)

    clouds = _clouds(out, cfg, notes)
    amcl = checked(
        "amcl_pose",
        _series(out, "amcl_pose", ("x", "y", "yaw", "cov")),
        lambda s: (
            values.pose_rows(s.cols["x"], s.cols["y"], s.cols["yaw"])
            & values.covariance_rows(s.cols["cov"])
        ),
    )
    if clouds is None and amcl is None:
        have = " or ".join(cfg.topics[r] for r in ("particle_cloud", "amcl_pose"))
        raise TraceError(name, f"no usable AMCL update: {have} carries no usable message")
    odom = None
    for role in ("odom", "tf"):
        odom = checked(
            role,
            _series(out, role, ("x", "y", "yaw", "vx")),
            lambda s: (
                values.pose_rows(s.cols["x"], s.cols["y"], s.cols["yaw"])
                & np.isfinite(s.cols["vx"])
            ),
        )
        if odom is not None or out.rows[role]:
            break
    goals = None
    for role in GOAL_ROLES:
        if role != "goal":
            out.rows[role] = _accepted_goals(out.rows[role])
        goals = checked(
            role,
            _series(out, role, ("x", "y", "yaw", "node")),
            lambda s: (
                (s.cols["node"] >= 0) | values.pose_rows(s.cols["x"], s.cols["y"], s.cols["yaw"])
            ),
        )
        if goals is not None:
            break
    cmd = checked(
        "cmd_vel",
        _series(out, "cmd_vel", ("vx", "wz")),
        lambda s: values.speed_rows(s.cols["vx"], s.cols["wz"], cfg.max_speed_m_s),
        f"non-finite, or faster than max_speed_m_s = {cfg.max_speed_m_s:g} m/s",
    )
    truth = checked(
        "truth",
        _series(out, "truth", ("state", "cell", "heading", "slowdown")),
        lambda s: np.isfinite(s.cols["slowdown"]),
    )
    return BagContents(
        path=path,
        label=name,
        topics=topics,
        custom=custom,
        clouds=clouds,
        amcl=amcl,
        odom=odom,
        cmd_vel=cmd,
        goals=goals,
        truth=truth,
        messages=n_msgs,
        partial=partial,
        dropped=tuple(notes),
    )


def _series(out: Collect, role: str, cols: tuple[str, ...]) -> Series | None:
    """A role's rows sorted by stamp (stable); a repeated stamp of a timing role kept once."""
    rows = out.rows[role]
    if not rows:
        return None
    order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")
    stamp = np.array([r[0] for r in rows], dtype=np.int64)[order]
    s = Series(stamp)
    for j, c in enumerate(cols, start=1):
        if c == "cov":
            s.cols[c] = np.array([r[j] for r in rows], dtype=np.float64).reshape(-1, 36)[order]
        else:
            s.cols[c] = np.array([r[j] for r in rows], dtype=np.float64)[order]
    if role in _ONCE:
        return s.take(np.r_[True, np.diff(stamp) != 0])
    return s


def _clouds(out: Collect, cfg: BagConfig, notes: list[str]) -> Clouds | None:
    """The clouds in file order, less those repeating the previous cloud's stamp and those with
    a particle the value checks refuse."""
    rows = out.rows["particle_cloud"]
    if not rows:
        return None
    stamp = np.array([r[0] for r in rows], dtype=np.int64)
    counts = np.array([r[1] for r in rows], dtype=np.int64)
    good = np.ones(stamp.size, dtype=bool)
    cols: list[list[np.ndarray]] = [[], [], [], []]
    arrays, out.cloud_arrays = out.cloud_arrays[::-1], []
    for lo in range(0, stamp.size, _BATCH):  # a batch's message bytes freed once it is columns
        batch = [arrays.pop() for _ in range(min(_BATCH, stamp.size - lo))]
        arr = np.concatenate(batch) if batch else np.zeros((0, 8))
        del batch
        x, y, w = (arr[:, j].astype(np.float64) for j in (0, 1, 7))
        yaw = checked_yaws(arr[:, 3:7].astype(np.float64))
        del arr
        c = counts[lo : lo + _BATCH]
        which = np.repeat(np.arange(c.size), c)
        bad = np.bincount(which[~values.particle_rows(x, y, yaw, w)], minlength=c.size)
        good[lo : lo + c.size] = bad == 0
        for j, col in enumerate((x, y, yaw, w)):
            cols[j].append(col)
    note = values.dropped_note(cfg.topics["particle_cloud"], stamp, good)
    if note:
        notes.append(note)
    ok = good & np.r_[True, np.diff(stamp) != 0]
    if not ok.any():
        return None
    offsets = np.zeros(int(ok.sum()) + 1, dtype=np.int64)
    np.cumsum(counts[ok], out=offsets[1:])
    keep = None if ok.all() else np.repeat(ok, counts)

    def cat(j: int) -> np.ndarray:
        col = np.concatenate(cols[j]) if cols[j] else np.zeros(0)
        return col if keep is None else col[keep]

    return Clouds(stamp[ok], offsets, cat(0), cat(1), cat(2), cat(3))


def _accepted_goals(rows: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
    """Action goal events -> one row per goal request (its first event: the client's and the
    server's events of one request are the same goal), less the requests the server refused."""
    refused = {r[5] for r in rows if not r[6]}
    first: dict[Any, tuple[Any, ...]] = {}
    for r in sorted((r for r in rows if r[6]), key=lambda r: r[0]):
        first.setdefault(r[5], r)
    return [r for k, r in first.items() if k not in refused]
