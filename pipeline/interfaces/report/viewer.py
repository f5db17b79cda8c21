"""Trace viewer pages: a trace on its map, drawn from its Foxglove well-known messages.

What Foxglove's 3D panel would show, as a static SVG: the map from ``/viz/map``
(foxglove.SceneUpdate: arc lines in their colours, node spheres and names), the true path from
``/viz/truth_pose`` (foxglove.PoseInFrame), the believed path from ``/viz/tf``
(foxglove.FrameTransforms map -> base_link) and the belief's most likely poses from
``/viz/belief`` (foxglove.PosesInFrame) at CLOUD_STEPS steps spread over the run.

Pages are made for a handful of traces: the first VIEWER_TRACES robot traces in id order whose
raw file is at hand and carries the Foxglove channels (traces written before them have none).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl
from mcap.exceptions import McapError

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import scan
from pipeline.formats.foxglove import read_viz
from pipeline.interfaces.report import svg_map

VIEWER_TRACES = 8
CLOUD_STEPS = 4
# colours no map line uses (arcs: grey corridors, blue doors, purple lobby, cost classes)
CLOUD_COLOURS = ("#2ca02c", "#ff7f0e", "#17becf", "#bcbd22")


@dataclass(frozen=True)
class TraceView:
    """What a trace's well-known messages say, ready to draw."""

    trace: str
    file: str
    start_ns: int
    steps: int
    segments: tuple[svg_map.Segment, ...]
    nodes: tuple[tuple[float, float, str], ...]
    true_path: tuple[tuple[float, float], ...]
    believed_path: tuple[tuple[float, float], ...]
    clouds: tuple[tuple[int, int, tuple[tuple[float, float, float], ...]], ...]  # step, ns, poses


def _hex(c: dict[str, float]) -> str:
    return "#" + "".join(f"{max(0, min(255, round(float(c[k]) * 255))):02x}" for k in "rgb")


def _yaw(q: dict[str, float]) -> float:
    return 2.0 * math.atan2(float(q["z"]), float(q["w"]))


def _xy(v: dict[str, Any]) -> tuple[float, float]:
    return float(v["x"]), float(v["y"])


def trace_view(path: Path, trace: str, shown: str) -> TraceView | None:
    """The view of one trace file, or None when it has no ``/viz/map`` message."""
    scene: dict[str, Any] | None = None
    start_ns = -1
    truth: list[tuple[float, float]] = []
    believed: list[tuple[float, float]] = []
    beliefs: list[tuple[int, dict[str, Any]]] = []
    for m in read_viz(path):
        if m.topic == "/viz/map" and scene is None:
            scene, start_ns = m.msg, m.log_time_ns
        elif m.topic == "/viz/truth_pose":
            truth.append(_xy(m.msg["pose"]["position"]))
        elif m.topic == "/viz/tf":
            believed += [_xy(t["translation"]) for t in m.msg["transforms"]]
        elif m.topic == "/viz/belief":
            beliefs.append((m.log_time_ns, m.msg))
    if scene is None:
        return None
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
    n = len(beliefs)
    picks = (
        sorted({round(i * (n - 1) / (CLOUD_STEPS - 1)) for i in range(CLOUD_STEPS)}) if n else []
    )
    clouds = tuple(
        (
            k,
            beliefs[k][0],
            tuple((*_xy(p["position"]), _yaw(p["orientation"])) for p in beliefs[k][1]["poses"]),
        )
        for k in picks
    )
    return TraceView(
        trace,
        shown,
        start_ns,
        n,
        tuple(segments),
        tuple(nodes),
        tuple(truth),
        tuple(believed),
        clouds,
    )


def viewer_traces(dp: DataPaths) -> list[TraceView]:
    """Views of the first VIEWER_TRACES robot traces (by id) that have the Foxglove channels."""
    if not dp.traces.exists():
        return []
    rows = (
        scan(dp, "traces")
        .filter(pl.col("kind") == "robot")
        .select("trace", "file")
        .sort("trace")
        .collect()
    )
    out: list[TraceView] = []
    for trace, shown in rows.iter_rows():
        p = Path(shown)
        p = p if p.is_absolute() else dp.root / p
        if not p.is_file():
            continue
        try:
            view = trace_view(p, str(trace), str(shown))
        except (OSError, ValueError, KeyError, TypeError, McapError):
            # a salvaged or since-damaged raw file: no viewer page, the rest of the report goes on
            continue
        if view is not None:
            out.append(view)
        if len(out) == VIEWER_TRACES:
            break
    return out
