"""Trace viewer data: a trace on its map, its belief, and the traversals recovered from it.

For the project's own traces, what Foxglove's 3D panel would show: the map from ``/viz/map``
(foxglove.SceneUpdate: arc lines in their colours, node spheres and names), the true path from
``/viz/truth_pose`` (foxglove.PoseInFrame), the believed path from ``/viz/tf``
(foxglove.FrameTransforms map -> base_link) and the belief's most likely poses from
``/viz/belief`` (foxglove.PosesInFrame) at CLOUD_STEPS steps spread over the run. For a ROS 2
bag: the site's map (the same SceneUpdate, from the world), the believed path from
``/amcl_pose`` (else the particle clouds' weighted means) and the most likely particles of
CLOUD_STEPS clouds; no true path. For both, the recovered traversals are the trace's rows of the
events table (arc, entry and exit), each with its arc's end nodes from the world.

Pages are made for a handful of traces: the first VIEWER_TRACES robot traces whose raw file is
at hand and readable, those the report names first (the implausible ones), then by id. Own traces
written before the Foxglove channels have none. On an object-store root each of these raw
traces (and the root's rosbag.yaml) is fetched into a scratch folder while its view is made.
"""

from __future__ import annotations

import itertools
import math
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from mcap.exceptions import McapError

from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats import rosbag
from pipeline.formats.catalog import scan
from pipeline.formats.foxglove import read_viz, scene_update
from pipeline.interfaces.report import svg_map
from pipeline.model.world import World

VIEWER_TRACES = 8
CLOUD_STEPS = 4
_CLOUD_PARTICLES = 30  # the most likely particles drawn of a bag's cloud


@dataclass(frozen=True)
class Recovered:
    """One recovered traversal: its event id, arc and end nodes (positions in metres from the
    world; None for an arc the world does not have), entry and exit (UTC ns), weight and the
    share of the Viterbi paths that support it."""

    event: int
    arc: int
    u: str
    v: str
    start: tuple[float, float] | None
    end: tuple[float, float] | None
    entry_ns: int
    exit_ns: int
    weight: float
    support_share: float


@dataclass(frozen=True)
class TraceView:
    """What a trace's messages and its recovered events say, ready to draw. Paths are points
    (x m, y m) with their times (``*_ns``, UTC ns, one per point)."""

    trace: str
    file: str
    kind: str  # "trace" (the project's MCAP) or "bag" (ROS 2)
    start_ns: int
    steps: int
    segments: tuple[svg_map.Segment, ...]
    nodes: tuple[tuple[float, float, str], ...]
    true_path: tuple[tuple[float, float], ...]
    believed_path: tuple[tuple[float, float], ...]
    clouds: tuple[tuple[int, int, tuple[tuple[float, float, float], ...]], ...]  # step, ns, poses
    believed_ns: tuple[int, ...] = ()
    true_ns: tuple[int, ...] = ()
    recovered: tuple[Recovered, ...] = ()


def _hex(c: dict[str, float]) -> str:
    return "#" + "".join(f"{max(0, min(255, round(float(c[k]) * 255))):02x}" for k in "rgb")


def _yaw(q: dict[str, float]) -> float:
    return 2.0 * math.atan2(float(q["z"]), float(q["w"]))


def _xy(v: dict[str, Any]) -> tuple[float, float]:
    return float(v["x"]), float(v["y"])


def _scene_parts(
    scene: dict[str, Any],
) -> tuple[tuple[svg_map.Segment, ...], tuple[tuple[float, float, str], ...]]:
    """A foxglove.SceneUpdate's lines (as segments with their colours) and named spheres."""
    segments: list[svg_map.Segment] = []
    nodes: list[tuple[float, float, str]] = []
    for ent in scene["entities"]:
        meta = {kv["key"]: kv["value"] for kv in ent["metadata"]}
        for line in ent["lines"]:
            pts = [_xy(p) for p in line["points"]]
            tip = (
                f"{ent['id']} ({meta.get('from', '')}-{meta.get('to', '')}) {meta.get('type', '')}"
            )
            for (x1, y1), (x2, y2) in itertools.pairwise(pts):
                segments.append(svg_map.Segment(x1, y1, x2, y2, _hex(line["color"]), 3.0, tip))
        names = [t["text"] for t in ent["texts"]]
        for i, sph in enumerate(ent["spheres"]):
            x, y = _xy(sph["pose"]["position"])
            nodes.append((x, y, names[i] if i < len(names) else ent["id"]))
    return tuple(segments), tuple(nodes)


def _picks(n: int) -> list[int]:
    """CLOUD_STEPS indices spread over n beliefs, first and last included."""
    return sorted({round(i * (n - 1) / (CLOUD_STEPS - 1)) for i in range(CLOUD_STEPS)}) if n else []


def _trace_view(path: Path, trace: str, shown: str) -> TraceView | None:
    """The view of one trace file, or None when it has no ``/viz/map`` message."""
    scene: dict[str, Any] | None = None
    start_ns = -1
    truth: list[tuple[float, float]] = []
    truth_ns: list[int] = []
    believed: list[tuple[float, float]] = []
    believed_ns: list[int] = []
    beliefs: list[tuple[int, dict[str, Any]]] = []
    for m in read_viz(path):
        if m.topic == "/viz/map" and scene is None:
            scene, start_ns = m.msg, m.log_time_ns
        elif m.topic == "/viz/truth_pose":
            truth.append(_xy(m.msg["pose"]["position"]))
            truth_ns.append(m.log_time_ns)
        elif m.topic == "/viz/tf":
            for t in m.msg["transforms"]:
                believed.append(_xy(t["translation"]))
                believed_ns.append(m.log_time_ns)
        elif m.topic == "/viz/belief":
            beliefs.append((m.log_time_ns, m.msg))
    if scene is None:
        return None
    segments, nodes = _scene_parts(scene)
    clouds = tuple(
        (
            k,
            beliefs[k][0],
            tuple((*_xy(p["position"]), _yaw(p["orientation"])) for p in beliefs[k][1]["poses"]),
        )
        for k in _picks(len(beliefs))
    )
    return TraceView(
        trace,
        shown,
        "trace",
        start_ns,
        len(beliefs),
        segments,
        nodes,
        tuple(truth),
        tuple(believed),
        clouds,
        believed_ns=tuple(believed_ns),
        true_ns=tuple(truth_ns),
    )


def _bag_view(path: Path, trace: str, shown: str, world: World, cfg: rosbag.BagConfig) -> TraceView:
    """The view of one ROS 2 bag on the site's map (raises TraceError for an unreadable bag)."""
    bag = rosbag.read_bag(path, cfg, label=shown)
    clouds = bag.clouds
    if bag.amcl is not None and len(bag.amcl):
        stamps = bag.amcl.stamp
        xs, ys = bag.amcl.cols["x"], bag.amcl.cols["y"]
    elif clouds is not None and len(clouds):
        stamps = clouds.stamp
        sums = [
            np.add.reduceat(a * clouds.weight, clouds.offsets[:-1]) for a in (clouds.x, clouds.y)
        ]
        total = np.add.reduceat(clouds.weight, clouds.offsets[:-1])
        xs, ys = (s / np.where(total > 0, total, 1.0) for s in sums)
    else:
        stamps, xs, ys = np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    picked: list[tuple[int, int, tuple[tuple[float, float, float], ...]]] = []
    if clouds is not None:
        for k in _picks(len(clouds)):
            lo, hi = int(clouds.offsets[k]), int(clouds.offsets[k + 1])
            order = lo + np.argsort(-clouds.weight[lo:hi], kind="stable")[:_CLOUD_PARTICLES]
            poses = tuple(
                (float(clouds.x[i]), float(clouds.y[i]), float(clouds.yaw[i])) for i in order
            )
            picked.append((k, int(clouds.stamp[k]), poses))
    start = int(stamps[0]) if stamps.size else 0
    segments, nodes = _scene_parts(scene_update(world, start))
    return TraceView(
        trace,
        shown,
        "bag",
        start,
        len(clouds) if clouds is not None else int(stamps.size),
        segments,
        nodes,
        (),
        tuple(zip(xs.tolist(), ys.tolist(), strict=True)),
        tuple(picked),
        believed_ns=tuple(int(t) for t in stamps.tolist()),
    )


def recovered_events(dp: DataPaths | Store, trace: str, world: World) -> tuple[Recovered, ...]:
    """The trace's recovered traversals (events table), by entry time then event id."""
    ev = (
        scan(dp, "events")
        .filter((pl.col("trace") == trace) & (pl.col("kind") == "traversal"))
        .select("event", "arc", "entry_ns", "exit_ns", "weight", "support_share")
        .sort("entry_ns", "event")
        .collect()
    )
    out = []
    for event, arc, entry, exit_, weight, share in ev.iter_rows():
        a = world.arcs.get(int(arc))
        ends = (world.nodes[a.u], world.nodes[a.v]) if a is not None else None
        out.append(
            Recovered(
                int(event),
                int(arc),
                a.u if a else "?",
                a.v if a else "?",
                (float(ends[0].x), float(ends[0].y)) if ends else None,
                (float(ends[1].x), float(ends[1].y)) if ends else None,
                int(entry),
                int(exit_),
                float(weight),
                float(share) if share is not None else 1.0,
            )
        )
    return tuple(out)


@contextmanager
def _raw_folder(dp: DataPaths | Store) -> Iterator[Path]:
    """The folder that the raw files' stored paths are relative to: the data root, or for an
    object-store root a scratch folder that :func:`_fetch` fills (removed after)."""
    if isinstance(dp, DataPaths):
        yield dp.root
        return
    with tempfile.TemporaryDirectory(prefix="sitcost-report-") as tmp:
        if dp.exists(rosbag.CONFIG_NAME):
            dp.get(rosbag.CONFIG_NAME, Path(tmp) / rosbag.CONFIG_NAME)
        yield Path(tmp)


def _fetch(dp: Store, name: str, folder: Path) -> None:
    """Copy the raw object ``name`` (a file, or every object of a rosbag2 folder) into
    ``folder``; nothing when the store has neither."""
    if dp.exists(name):
        dp.get(name, folder / name)
        return
    for obj in dp.list(name):
        if obj.startswith(name.rstrip("/") + "/"):
            dp.get(obj, folder / obj)


def viewer_traces(
    dp: DataPaths | Store, world: World, first: Sequence[str] = ()
) -> list[TraceView]:
    """Views of the first VIEWER_TRACES robot traces whose raw file is readable: the project's
    traces with the Foxglove channels, and bags (on ``world``'s map). The traces in ``first``
    come first (in their order), then the others by id."""
    with _raw_folder(dp) as folder:
        return _views(dp, folder, world, first)


def _views(
    dp: DataPaths | Store, folder: Path, world: World, first: Sequence[str]
) -> list[TraceView]:
    if isinstance(dp, DataPaths) and not dp.traces.exists():
        return []
    rank = {t: i for i, t in enumerate(first)}
    rows = (
        scan(dp, "traces")
        .filter(pl.col("kind") == "robot")
        .select("trace", "file")
        .sort("trace")
        .collect()
    )
    rows = rows.sort(
        pl.col("trace").replace_strict(rank, default=len(rank), return_dtype=pl.Int64),
        maintain_order=True,
    )
    cfg: rosbag.BagConfig | None = None
    out: list[TraceView] = []
    for trace, shown in rows.iter_rows():
        p = Path(shown)
        if isinstance(dp, Store) and not p.is_absolute():
            _fetch(dp, p.as_posix(), folder)
        p = p if p.is_absolute() else folder / p
        if not p.exists():
            continue
        try:
            if rosbag.is_bag(p):
                cfg = cfg or rosbag.load_config(folder)
                view: TraceView | None = _bag_view(p, str(trace), str(shown), world, cfg)
            elif p.is_file():
                view = _trace_view(p, str(trace), str(shown))
            else:
                continue
        except (OSError, ValueError, KeyError, TypeError, McapError, SitcostError):
            # a salvaged or since-damaged raw file: no viewer page, the rest of the report goes on
            continue
        if view is not None:
            out.append(_with_events(view, recovered_events(dp, str(trace), world)))
        if len(out) == VIEWER_TRACES:
            break
    return out


def _with_events(view: TraceView, events: tuple[Recovered, ...]) -> TraceView:
    return replace(view, recovered=events)
