"""Score recovered traversals against the independent writer's truth.

    python -m tests.independent.score --truth DIR --data DATAROOT [--json FILE]

The recovered events are the dataset's ``events`` table (kind = traversal), read with
``sitcost --data DATAROOT sql``; the truth is DIR/indie_truth/*.json (or DIR itself). A nav2
edge maps onto the world's arcs that list it (``forward``/``reverse`` of the world spec in
DATAROOT/worlds/): one arc, or a chain of arcs where the importer split a skip edge.

Matching rule (one-to-one, per trace): a true traversal of nav2 edge e and a recovered event
match when the event's arc is one of e's arcs and their time intervals have an IoU >= 0.5;
pairs are taken greedily by IoU, highest first. A true traversal left over whose edge maps onto
several arcs then matches a run of consecutive left-over events on those arcs, merged into one
interval (IoU >= 0.5; its weight the length-weighted mean of theirs). The events table carries
no direction, so direction is not checked. Precision = matched events / events, recall =
matched true traversals / true traversals.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import yaml

from tests.independent.write import TRUTH_DIR

IOU_MIN = 0.5
TOO_FAST = 0.5  # weight below this: faster than twice the nominal speed


@dataclass(frozen=True)
class Event:
    trace: str
    arc: int
    entry_ns: int
    exit_ns: int
    weight: float
    length_m: float = 0.0


@dataclass(frozen=True)
class Truth:
    trace: str
    edge: int
    entry_ns: int
    exit_ns: int
    weight: float
    length_m: float


def iou(a0: int, a1: int, b0: int, b1: int) -> float:
    inter = min(a1, b1) - max(a0, b0)
    if inter <= 0:
        return 0.0
    return inter / (max(a1, b1) - min(a0, b0))


def load_truth(folder: Path) -> list[Truth]:
    d = folder / TRUTH_DIR if (folder / TRUTH_DIR).is_dir() else folder
    out = []
    for f in sorted(d.glob("*.json")):
        doc = json.loads(f.read_text())
        if "traversals" not in doc:
            continue
        for t in doc["traversals"]:
            out.append(
                Truth(
                    doc["bag"],
                    int(t["edge"]),
                    int(t["entry_ns"]),
                    int(t["exit_ns"]),
                    float(t["weight"]),
                    float(t["length_m"]),
                )
            )
    return out


def world_edge_arcs(world_yaml: Path) -> tuple[dict[int, list[int]], dict[int, float]]:
    """nav2 edge id -> the arcs it maps onto, and arc -> length (m), from a world spec."""
    spec = yaml.safe_load(world_yaml.read_text())
    xy = {str(n["id"]): (float(n["x"]), float(n["y"])) for n in spec["nodes"]}
    edge_arcs: dict[int, list[int]] = {}
    length: dict[int, float] = {}
    for a in spec["arcs"]:
        (x0, y0), (x1, y1) = xy[str(a["from"])], xy[str(a["to"])]
        length[int(a["id"])] = float(np.hypot(x1 - x0, y1 - y0))
        for e in [*a.get("forward", []), *a.get("reverse", [])]:
            edge_arcs.setdefault(int(e), []).append(int(a["id"]))
    return edge_arcs, length


def _sql(data: Path, query: str) -> pl.DataFrame:
    exe = Path(sys.executable).with_name("sitcost")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "pipeline.interfaces.cli"]
    tmp = Path(tempfile.mkdtemp(prefix="score-"))
    try:
        out = tmp / "answer.parquet"
        subprocess.run(
            [*cmd, "--data", str(data), "sql", query, "--parquet", str(out)],
            check=True,
            capture_output=True,
        )
        return pl.read_parquet(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load_recovered(data: Path) -> tuple[list[Event], dict[int, list[int]], dict[str, str]]:
    """The dataset's traversal events, the nav2 edge -> arcs map of its world, and the world
    hash of each trace."""
    traces = _sql(data, "select trace, world_hash from traces")
    hashes = dict(zip(traces["trace"].to_list(), traces["world_hash"].to_list(), strict=True))
    worlds = sorted(set(hashes.values()))
    edge_arcs: dict[int, list[int]] = {}
    length: dict[int, float] = {}
    for h in worlds:
        ea, ln = world_edge_arcs(data / "worlds" / f"{h}.yaml")
        edge_arcs.update(ea)
        length.update(ln)
    ev = _sql(
        data,
        "select trace, arc, entry_ns, exit_ns, weight from events "
        "where kind = 'traversal' order by trace, entry_ns, event",
    )
    events = [
        Event(
            r["trace"],
            int(r["arc"]),
            int(r["entry_ns"]),
            int(r["exit_ns"]),
            float(r["weight"]),
            length.get(int(r["arc"]), 0.0),
        )
        for r in ev.iter_rows(named=True)
    ]
    return events, edge_arcs, hashes


def _match(
    truth: list[Truth], events: list[Event], edge_arcs: dict[int, list[int]]
) -> tuple[list[tuple[Truth, Event]], set[int]]:
    """Matched (truth, recovered) pairs and the indices of the events they consumed."""
    by_trace: dict[str, list[int]] = {}
    for j, e in enumerate(events):
        by_trace.setdefault(e.trace, []).append(j)
    cand: list[tuple[float, int, int]] = []
    for i, t in enumerate(truth):
        arcs = set(edge_arcs.get(t.edge, [t.edge]))
        for j in by_trace.get(t.trace, []):
            e = events[j]
            if e.arc in arcs:
                u = iou(t.entry_ns, t.exit_ns, e.entry_ns, e.exit_ns)
                if u >= IOU_MIN:
                    cand.append((-u, i, j))
    cand.sort()
    used_t: set[int] = set()
    used_e: set[int] = set()
    pairs: list[tuple[Truth, Event]] = []
    for _, i, j in cand:
        if i not in used_t and j not in used_e:
            used_t.add(i)
            used_e.add(j)
            pairs.append((truth[i], events[j]))
    # a skip edge split into a chain: a run of consecutive left-over events on its arcs
    for i, t in enumerate(truth):
        arcs = set(edge_arcs.get(t.edge, [t.edge]))
        if i in used_t or len(arcs) < 2:
            continue
        free = [j for j in by_trace.get(t.trace, []) if j not in used_e]
        best: tuple[float, list[int]] = (0.0, [])
        k = 0
        while k < len(free):
            run: list[int] = []
            while k < len(free) and events[free[k]].arc in arcs:
                run.append(free[k])
                k += 1
            k += 1 if not run else 0
            if run:
                u = iou(t.entry_ns, t.exit_ns, events[run[0]].entry_ns, events[run[-1]].exit_ns)
                if u > best[0]:
                    best = (u, run)
        if best[0] >= IOU_MIN:
            run = best[1]
            es = [events[j] for j in run]
            ln = sum(e.length_m for e in es) or 1.0
            w = sum(e.weight * e.length_m for e in es) / ln
            merged = Event(t.trace, es[0].arc, es[0].entry_ns, es[-1].exit_ns, w, ln)
            used_t.add(i)
            used_e.update(run)
            pairs.append((t, merged))
    return pairs, used_e


def _overlap(events: list[Event]) -> tuple[float, int, dict[str, float]]:
    """Seconds during which two or more events of a trace are under way (summed over traces),
    the events that overlap another of their trace, and the seconds per trace."""
    per: dict[str, list[Event]] = {}
    for e in events:
        per.setdefault(e.trace, []).append(e)
    total, overlapping, by_trace = 0.0, 0, {}
    for tr, es in per.items():
        es.sort(key=lambda e: (e.entry_ns, e.exit_ns))
        edges = sorted([(e.entry_ns, 1) for e in es] + [(e.exit_ns, -1) for e in es])
        depth, last, secs = 0, 0, 0.0
        for t, d in edges:
            if depth >= 2:
                secs += (t - last) / 1e9
            depth += d
            last = t
        by_trace[tr] = secs
        total += secs
        end, prev = -(2**62), -1
        flags = [False] * len(es)
        for k, e in enumerate(es):
            if e.entry_ns < end:
                flags[k] = flags[prev] = True
            if e.exit_ns > end:
                end, prev = e.exit_ns, k
        overlapping += sum(flags)
    return total, overlapping, by_trace


def _q(x: list[float], q: float) -> float:
    return float(np.quantile(x, q)) if x else float("nan")


def score(
    truth: list[Truth], events: list[Event], edge_arcs: dict[int, list[int]]
) -> dict[str, Any]:
    """The figures of one recovery: see the module's matching rule."""
    traces = {t.trace for t in truth}
    events = [e for e in events if e.trace in traces]
    pairs, used = _match(truth, events, edge_arcs)
    m = len(pairs)
    precision = m / len(events) if events else 0.0
    recall = m / len(truth) if truth else 0.0
    f1 = 2 * precision * recall / (precision + recall) if m else 0.0
    werr = [abs(e.weight - t.weight) for t, e in pairs]
    entry = [(e.entry_ns - t.entry_ns) / 1e9 for t, e in pairs]
    exit_ = [(e.exit_ns - t.exit_ns) / 1e9 for t, e in pairs]
    ratio = [(e.exit_ns - e.entry_ns) / max(1, t.exit_ns - t.entry_ns) for t, e in pairs]
    short = [r for (t, _), r in zip(pairs, ratio, strict=True) if t.length_m < 2.0]
    overlap_s, overlapping, per_trace = _overlap(events)
    too_fast = sum(e.weight < TOO_FAST for e in events)
    return {
        "traces": len(traces),
        "true_traversals": len(truth),
        "recovered_events": len(events),
        "matched": m,
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "weight_error_median": _q(werr, 0.5),
        "weight_error_p90": _q(werr, 0.9),
        "overlap_s": overlap_s,
        "overlap_s_per_trace": overlap_s / max(1, len(traces)),
        "traces_with_overlap": sum(v > 0 for v in per_trace.values()),
        "overlapping_events": overlapping,
        "too_fast_events": int(too_fast),
        "entry_error_s_median": _q(entry, 0.5),
        "entry_abs_error_s_p90": _q(np.abs(entry).tolist(), 0.9),
        "exit_error_s_median": _q(exit_, 0.5),
        "exit_abs_error_s_p90": _q(np.abs(exit_).tolist(), 0.9),
        "duration_ratio_median": _q(ratio, 0.5),
        "duration_ratio_median_under_2m": _q(short, 0.5),
        "unmatched_events": len(events) - len(used),
        "rule": f"same nav2 edge (its arcs), time IoU >= {IOU_MIN}, one-to-one, greedy by IoU",
    }


LINES = [
    ("traces", "traces", "{:d}"),
    ("true traversals", "true_traversals", "{:d}"),
    ("recovered events", "recovered_events", "{:d}"),
    ("precision", "precision", "{:.3f}"),
    ("recall", "recall", "{:.3f}"),
    ("F1", "f1", "{:.3f}"),
    ("weight error, median", "weight_error_median", "{:.3f}"),
    ("weight error, p90", "weight_error_p90", "{:.3f}"),
    ("overlap, s per trace", "overlap_s_per_trace", "{:.2f}"),
    ("events overlapping another", "overlapping_events", "{:d}"),
    (f"events faster than 2x (weight < {TOO_FAST})", "too_fast_events", "{:d}"),
    ("entry error, median s (+ late)", "entry_error_s_median", "{:+.2f}"),
    ("entry |error| p90, s", "entry_abs_error_s_p90", "{:.2f}"),
    ("exit error, median s (+ late)", "exit_error_s_median", "{:+.2f}"),
    ("exit |error| p90, s", "exit_abs_error_s_p90", "{:.2f}"),
    ("duration ratio, median", "duration_ratio_median", "{:.2f}"),
    ("duration ratio, edges < 2 m", "duration_ratio_median_under_2m", "{:.2f}"),
]


def render(fig: dict[str, Any]) -> str:
    rows = [f"  {label:<40} {fmt.format(fig[key])}" for label, key, fmt in LINES]
    return "\n".join([*rows, f"  matching: {fig['rule']}"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tests.independent.score",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--truth", type=Path, required=True, help="the writer's --out (or its truth)")
    ap.add_argument("--data", type=Path, required=True, help="the processed dataset's root")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    a = ap.parse_args(argv)
    truth = load_truth(a.truth)
    events, edge_arcs, _ = load_recovered(a.data)
    fig = score(truth, events, edge_arcs)
    print(render(fig))
    if a.json:
        a.json.write_text(json.dumps(fig, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
