"""Recovery health of one trace without ground truth: overlap, impossible speeds, and the share
of the moving time that the recovered traversals explain (schema ``health``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.model.world import Arc

TOO_FAST = 2.0  # a traversal faster than this many times the top speed is impossible
EXPLAINED_MIN = 0.8  # a plausible trace's events explain at least this share of moving time
AGREEMENT_MIN = 0.9  # and the route server, where recorded, agrees on this share of them


def overlap(entry_ns: np.ndarray, exit_ns: np.ndarray) -> tuple[float, int]:
    """(seconds covered by two or more intervals at once, intervals overlapping another)."""
    if entry_ns.size < 2:
        return 0.0, 0
    order = np.argsort(entry_ns, kind="stable")
    lo, hi = entry_ns[order].astype(np.int64), exit_ns[order].astype(np.int64)
    # a sweep over the interval ends: depth > 1 is overlap
    t = np.r_[lo, hi]
    d = np.r_[np.ones(lo.size, dtype=np.int64), -np.ones(hi.size, dtype=np.int64)]
    o = np.lexsort((d, t))  # at a tie an end comes before a start: touching is no overlap
    t, depth = t[o], np.cumsum(d[o])
    twice = float(np.sum(np.diff(t)[depth[:-1] > 1])) / 1e9
    reach = np.maximum.accumulate(hi)
    bad = np.zeros(lo.size, dtype=bool)
    bad[1:] = lo[1:] < reach[:-1]
    # the one overlapped by a later interval counts too
    nxt = np.r_[lo[1:], np.iinfo(np.int64).max]
    bad |= hi > nxt
    return twice, int(bad.sum())


def explained(
    move_lo: np.ndarray, move_hi: np.ndarray, entry_ns: np.ndarray, exit_ns: np.ndarray
) -> tuple[float, float]:
    """(seconds moving, share of them inside some event); intervals in ns."""
    moving = float(np.sum(move_hi - move_lo)) / 1e9
    if moving <= 0:
        return 0.0, float("nan")
    if entry_ns.size == 0:
        return moving, 0.0
    # the events' union as disjoint intervals, and the time it covers up to each instant
    order = np.argsort(entry_ns, kind="stable")
    lo, hi = entry_ns[order].astype(np.int64), exit_ns[order].astype(np.int64)
    reach = np.maximum.accumulate(hi)
    new = np.r_[True, lo[1:] > reach[:-1]]
    ulo, uhi = lo[new], np.maximum.reduceat(hi, np.flatnonzero(new))
    before = np.r_[0, np.cumsum(uhi - ulo)[:-1]]

    def covered(t: np.ndarray) -> np.ndarray:
        i = np.searchsorted(ulo, t, side="right") - 1
        j = np.maximum(i, 0)
        got = before[j] + np.clip(t - ulo[j], 0, uhi[j] - ulo[j])
        return np.where(i >= 0, got, 0)

    inside = float(np.sum(covered(move_hi) - covered(move_lo))) / 1e9
    return moving, min(1.0, inside / moving)


def trace_health(
    method: str,
    events: pl.DataFrame,
    arcs: Mapping[int, Arc],
    top_speed_m_s: float,
    move_lo: np.ndarray,
    move_hi: np.ndarray,
    route_agreement: float = float("nan"),
) -> pl.DataFrame:
    """The health row of one trace from its events (schema ``events``), the world's arcs, the
    top speed, the intervals when the robot moved (ns) and the route server's agreement. The
    moving time explained is inside a traversal or in a node passage between two traversals of
    arcs that meet there (the paper's events leave a node's cell to neither)."""
    tr = events.filter(pl.col("kind") == "traversal")
    lo = tr["entry_ns"].to_numpy().astype(np.int64)
    hi = tr["exit_ns"].to_numpy().astype(np.int64)
    ov, n_ov = overlap(lo, hi)
    dur = np.maximum((hi - lo) / 1e9, 1e-9)
    ids = tr["arc"].to_list()
    length = np.array([arcs[int(a)].length for a in ids], dtype=np.float64)
    fast = int(np.sum(length / dur > TOO_FAST * top_speed_m_s))
    order = np.argsort(lo, kind="stable")
    gap_lo, gap_hi = [], []
    for i, j in zip(order[:-1].tolist(), order[1:].tolist(), strict=True):
        a, b = arcs[int(ids[i])], arcs[int(ids[j])]
        if hi[i] < lo[j] and {a.u, a.v} & {b.u, b.v}:
            gap_lo.append(hi[i])
            gap_hi.append(lo[j])
    moving, share = explained(
        move_lo,
        move_hi,
        np.r_[lo, np.array(gap_lo, np.int64)],
        np.r_[hi, np.array(gap_hi, np.int64)],
    )
    why = []
    if ov > 0:
        why.append(f"{ov:.1f} s of overlapping traversals ({n_ov} events)")
    if fast:
        why.append(f"{fast} of {tr.height} traversals faster than {TOO_FAST:g}x the top speed")
    if moving > 0 and share < EXPLAINED_MIN:
        why.append(f"traversals explain {share:.0%} of the {moving:.0f} s moving")
    if route_agreement < AGREEMENT_MIN:  # (NaN: no route server to ask)
        why.append(f"the route server agrees on {route_agreement:.0%} of the traversals")
    df = pl.DataFrame(
        {
            "method": [method],
            "n_events": [tr.height],
            "overlap_s": [ov],
            "n_overlapping": [n_ov],
            "top_speed_m_s": [top_speed_m_s],
            "n_too_fast": [fast],
            "moving_s": [moving],
            "explained_share": pl.Series([_null_nan(share)], dtype=pl.Float64),
            "route_agreement": pl.Series([_null_nan(route_agreement)], dtype=pl.Float64),
            "plausible": [not why],
            "warning": ["; ".join(why)],
        }
    )
    out = pl.from_arrow(tables.conform("health", df))
    assert isinstance(out, pl.DataFrame)
    return out


def _null_nan(x: float) -> float | None:
    """NaN (no figure) as a null: a table of NaNs never equals itself."""
    return None if np.isnan(x) else x


def moving_intervals(t_ns: np.ndarray, moving: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sample intervals (t_{i-1}, t_i] whose sample i is moving, as (starts, ends) ns."""
    i = np.flatnonzero(moving[1:]) + 1
    return t_ns[i - 1].astype(np.int64), t_ns[i].astype(np.int64)
