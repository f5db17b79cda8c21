"""Where the lookup's answer changes in time: the windows of constant weights over [t0, t1).

A situation's weights depend on time only through the local time of day (``ct_s``, whole
seconds since local midnight), the local day of week and the local date, month and year. Between
two consecutive candidate instants none of those crosses a bound of any leaf, so every arc's
weight is constant there. The candidates are every local midnight, every instant whose wall
time is the first whole second past a ``ct_s`` bound of some leaf (both occurrences on a day
whose clock goes back), and the site's UTC offset changes. Neighbouring pieces with the same
weights are merged, so a window ends exactly where some arc's weight changes (or at t1).

Instants are Unix UTC nanoseconds; the situation is the static export's: a fixed speed, prior
arc and goal unknown unless given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

import numpy as np

from pipeline.core.errors import UsageError
from pipeline.model import clock
from pipeline.model.costs import CATEGORICAL, DEFAULT_WEIGHT, CostLookup, Situation

__all__ = ["Window", "change_candidates", "offset_changes", "windows"]

_NS = 1_000_000_000
_DAY_S = 86_400
_BLOCK = 64  # instants evaluated together (a block x leaves of booleans at a time)


@dataclass(frozen=True)
class Window:
    """[start_ns, end_ns) in Unix UTC ns, and every asked arc's weight throughout it."""

    start_ns: int
    end_ns: int
    weights: dict[int, float]


def _ct_bounds(lookup: CostLookup) -> list[int]:
    """Whole seconds of the day at which some leaf's ``ct_s`` test ``lo < x <= hi`` flips.

    The lookup clamps x to the arc's training range first; that moves x only where it stays
    on one side of every bound inside the range, so the range's ends flip nothing.
    """
    t = lookup.table
    vals = np.concatenate(
        [t[c].drop_nulls().to_numpy().astype(np.float64) for c in ("ct_s_lo", "ct_s_hi")]
    )
    secs = {math.floor(v) + 1 for v in vals if math.isfinite(v)}  # first integer x > v
    return sorted(s for s in secs if 0 < s < _DAY_S)


def _utc_ns(aware: datetime) -> int:
    delta = aware.astimezone(UTC) - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta // timedelta(microseconds=1)) * 1000


def _offset_s(t_ns: int, tz: str) -> float:
    off = clock.zone(tz).utcoffset(datetime.fromtimestamp(t_ns // _NS, UTC))
    return 0.0 if off is None else off.total_seconds()


def offset_changes(tz: str, t0_ns: int, t1_ns: int) -> list[int]:
    """The instants in (t0, t1) at which zone ``tz``'s UTC offset changes (whole seconds)."""
    out = []
    step = 6 * 3600 * _NS  # no zone changes its offset twice within six hours
    a = t0_ns - t0_ns % _NS
    while a < t1_ns:
        b = min(a + step, t1_ns + _NS)
        if _offset_s(a, tz) != _offset_s(b, tz):
            lo, hi = a // _NS, b // _NS  # offset(lo) != offset(hi): bisect to the first second
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _offset_s(mid * _NS, tz) == _offset_s(lo * _NS, tz):
                    lo = mid
                else:
                    hi = mid
            if t0_ns < hi * _NS < t1_ns:
                out.append(hi * _NS)
        a = b
    return out


def change_candidates(lookup: CostLookup, tz: str, t0_ns: int, t1_ns: int) -> list[int]:
    """Sorted instants in [t0, t1) that start a piece of constant weights (t0 first)."""
    zone = clock.zone(tz)
    secs = [0, *_ct_bounds(lookup)]
    first = clock.local_datetime(t0_ns, tz).date() - timedelta(days=1)
    last = clock.local_datetime(t1_ns, tz).date() + timedelta(days=1)
    got = {t0_ns, *offset_changes(tz, t0_ns, t1_ns)}
    day = first
    while day <= last:
        midnight = datetime.combine(day, datetime.min.time())
        for s in secs:
            wall = midnight + timedelta(seconds=s)
            for fold in (0, 1):  # a repeated wall time (clock going back) happens twice
                t = _utc_ns(wall.replace(tzinfo=zone, fold=fold))
                if t0_ns < t < t1_ns:
                    got.add(t)
        day += timedelta(days=1)
    return sorted(got)


def _day_weights(lookup: CostLookup, day: Situation, ct_s: list[int]) -> np.ndarray:
    """Weights (len(ct_s), len(lookup.arcs)) of one local day's situation at these seconds of
    the day: :meth:`CostLookup.weight_array` with only the time of day varying, NaN (no leaf
    holds the situation) as the default weight."""
    if lookup.arcs.size == 0:
        return np.ones((len(ct_s), 0))
    x = day.numeric()
    leaf = lookup.arc_of_leaf
    xl = np.clip(x[:, None], lookup.rmin, lookup.rmax)[:, leaf]
    base = ((lookup.lo < xl) & (xl <= lookup.hi))[1:].all(axis=0)  # NUMERIC[0] is ct_s
    for name in CATEGORICAL:
        cat = lookup.cats[name]
        j = cat.vocab.get(day.category(name))  # type: ignore[arg-type]
        if j is not None:  # a category unknown to every arc is ignored (CostLookup)
            base &= cat.member[:, j] | cat.unseen_leaf[:, j]
    ct = np.asarray(ct_s, dtype=np.float32).astype(np.float64)[:, None]
    ctl = np.minimum(np.maximum(ct, lookup.rmin[0][leaf]), lookup.rmax[0][leaf])
    mask = base & (lookup.lo[0] < ctl) & (ctl <= lookup.hi[0])
    # per (row, arc) sums in leaf order, as CostLookup's bincounts add them: the same floats
    m = lookup.arcs.size
    cell = (np.arange(len(ct_s))[:, None] * m + leaf[None, :])[mask]
    value = np.broadcast_to(lookup.value, mask.shape)[mask]
    sw = np.broadcast_to(lookup.sample_weight, mask.shape)[mask]
    size = len(ct_s) * m

    def total(weights: np.ndarray | None) -> np.ndarray:
        return np.bincount(cell, weights=weights, minlength=size).reshape(len(ct_s), m)

    count, single, num, den = total(None), total(value), total(value * sw), total(sw)
    with np.errstate(invalid="ignore", divide="ignore"):
        many = num / den
    return np.where(count == 1, single, np.where(count == 0, DEFAULT_WEIGHT, many))


def windows(
    lookup: CostLookup,
    arcs: list[int],
    tz: str,
    t0_ns: int,
    t1_ns: int,
    speed_cm_s: float,
    prior_arc: int | None = None,
    goal: str | None = None,
) -> list[Window]:
    """The windows tiling [t0, t1): each a maximal run of constant weights of ``arcs``.

    Weights are those of ``CostLookup.weights`` in the local situation at the window's start
    (zone ``tz``), with its fallbacks (an arc without rows weighs 1.0).
    """
    if not t0_ns < t1_ns:
        raise UsageError(f"empty time range: {t0_ns} ns is not before {t1_ns} ns")
    cands = change_candidates(lookup, tz, t0_ns, t1_ns)
    local = [clock.local_datetime(t, tz) for t in cands]
    table = np.empty((len(cands), lookup.arcs.size))
    by_day: dict[date, list[int]] = {}
    for i, t in enumerate(local):
        by_day.setdefault(t.date(), []).append(i)
    for d, rows in by_day.items():
        day = Situation(datetime.combine(d, datetime.min.time()), speed_cm_s, prior_arc, goal)
        secs = [local[i].hour * 3600 + local[i].minute * 60 + local[i].second for i in rows]
        for k in range(0, len(rows), _BLOCK):
            table[rows[k : k + _BLOCK]] = _day_weights(lookup, day, secs[k : k + _BLOCK])
    starts = [0, *(i for i in range(1, len(cands)) if not np.array_equal(table[i], table[i - 1]))]
    index = lookup.arc_index
    out = []
    for k, i in enumerate(starts):
        end = cands[starts[k + 1]] if k + 1 < len(starts) else t1_ns
        row = table[i].tolist()
        w = {a: row[index[a]] if a in index else DEFAULT_WEIGHT for a in arcs}
        out.append(Window(cands[i], end, w))
    return out
