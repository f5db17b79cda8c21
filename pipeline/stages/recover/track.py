"""A decoded state path -> the arcs it drove, with the instants it left and reached each node.

The path (one arc-position state per AMCL update) is expanded into a walk of elements, arcs
and nodes in turn, along the route the decoder took between two updates. Time between
updates comes from the odometry (20 Hz): ``O(t)``, the distance it has driven (increments
under ``DEADBAND_M`` per sample count as standing still), is monotone, so a node crossing is a
value ``O_n`` and the robot reached node n at the first instant ``O >= O_n`` and left it at the
last instant ``O <= O_n``. Standing still at a node (turning in place, a goal's stop) lies
between the two: when the odometry stood still within ``SNAP_M`` of ``O_n`` the crossing is
that stretch. ``O_n`` is estimated, best first: from the updates taken standing at the node;
from each arc beside it, a line ``offset = O + c`` fitted to the clouds' local means projected
onto the arc (the scale too on long stretches); from the decoded positions themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.model.arcs import ArcModel

DEADBAND_M = 0.0005  # odometry increments below this (m per sample) are no motion
SNAP_M = 0.15  # a standstill this close (odometry distance) to a crossing is at the node
STILL_S = 0.2  # shortest standstill taken as one
STILL_M = 0.02  # an update this close (odometry) to the one before or after stood still
LOCAL_M = 1.0  # particles this close to the decoded position make its local mean
FIT_MIN_M = 2.0  # an arc stretch this long (odometry) fits its scale too
SCALE = (0.95, 1.05)  # the odometry scale a fit may take


@dataclass
class Element:
    """An arc (directed arc index) or a node (node index) of the walk, with its updates."""

    kind: str  # "arc" or "node"
    id: int
    steps: list[int] = field(default_factory=list)
    at: float = float("nan")  # node: path distance where it is reached, m


@dataclass(frozen=True)
class Crossing:
    """Where the walk passed a node: the instants it reached and left it, ns."""

    node: int
    arrive_ns: int
    leave_ns: int


@dataclass(frozen=True)
class Drive:
    """One complete traversal of a directed arc, node to node."""

    arc: int  # directed arc index
    entry_ns: int  # left the start node
    exit_ns: int  # reached the end node
    entry_step: int  # first update on the arc (or the nearest one)
    exit_step: int  # last update on the arc (>= entry_step)


def _route(
    am: ArcModel, a: int, b: int, delta: float
) -> tuple[list[tuple[str, int, float]], float]:
    """The walk tokens (("node", n, dist) reached, ("arc", d, dist) entered) from state a to b
    whose route distance is nearest ``delta``, and that distance (inf: none within reach)."""
    best: tuple[float, list[tuple[str, int, float]], float] = (np.inf, [], np.inf)
    reach = delta + 1.0 + 0.2 * delta
    target_arc = int(am.state_arc[b])
    target_off = am.offset(b)
    stack: list[tuple[int, float, float, list[tuple[str, int, float]]]] = []
    if a == b:
        best = (abs(delta), [], 0.0)
    if am.state_arc[a] < 0:
        for q in range(am.out_ptr[a], am.out_ptr[a + 1]):
            d = int(am.out_arc[q])
            stack.append((d, 0.0, 0.0, [("arc", d, 0.0)]))
    else:
        stack.append((int(am.state_arc[a]), am.offset(a), 0.0, []))
    while stack:
        d, s0, acc, toks = stack.pop()
        if d == target_arc and target_off > s0 + 1e-9:
            dist = acc + target_off - s0
            if abs(dist - delta) < best[0]:
                best = (abs(dist - delta), toks, dist)
        dist = acc + float(am.length[d]) - s0
        if dist > reach:
            continue
        n = int(am.end[d])
        here = [*toks, ("node", n, dist)]
        if n == b and abs(dist - delta) < best[0]:
            best = (abs(dist - delta), here, dist)
        for q in range(am.out_ptr[n], am.out_ptr[n + 1]):
            d2 = int(am.out_arc[q])
            stack.append((d2, 0.0, dist, [*here, ("arc", d2, dist)]))
    return best[1], best[2]


def walk(am: ArcModel, path: np.ndarray, delta: np.ndarray) -> tuple[list[Element], np.ndarray]:
    """The walk of a decoded path, and the path distance at each update (K,) m. A step with no
    route (never, for a decoder's path) breaks the walk: the arc around it is not complete."""
    p = np.zeros(path.size)
    first = int(path[0])
    els = [Element("node" if am.state_arc[first] < 0 else "arc", _eid(am, first), [0])]
    if els[0].kind == "node":
        els[0].at = 0.0
    for k in range(1, path.size):
        toks, dist = _route(am, int(path[k - 1]), int(path[k]), float(delta[k]))
        if not np.isfinite(dist):
            s = int(path[k])
            els.append(Element("gap", -1))
            els.append(Element("node" if am.state_arc[s] < 0 else "arc", _eid(am, s)))
            dist = float(delta[k])
        for kind, i, at in toks:
            els.append(Element(kind, i, [], p[k - 1] + at if kind == "node" else np.nan))
        p[k] = p[k - 1] + dist
        els[-1].steps.append(k)
    # a path that starts or ends inside an arc: its node there, where the odometry may still
    # show the robot at it (before the first update, after the last)
    if els[-1].kind == "arc":
        d = els[-1].id
        els.append(
            Element("node", int(am.end[d]), [], p[-1] + am.length[d] - am.offset(int(path[-1])))
        )
    if els[0].kind == "arc":
        els.insert(0, Element("node", int(am.start[els[0].id]), [], -am.offset(first)))
    return els, p


def _eid(am: ArcModel, s: int) -> int:
    return s if am.state_arc[s] < 0 else int(am.state_arc[s])


def odometry_distance(
    t_ns: np.ndarray, x: np.ndarray, y: np.ndarray, vx: np.ndarray | None = None
) -> np.ndarray:
    """The odometry's driven distance at each sample (n,) m, monotone, standstill exact: the
    reported speed integrated where the odometry reports one (a drifting frame moves the
    position of a robot that stands still), else the position increments."""
    if (
        vx is not None
        and vx.size == t_ns.size
        and np.isfinite(vx).all()
        and (np.abs(vx) > 0.01).any()
    ):
        dt = np.diff(t_ns) / 1e9
        inc = np.abs(vx[1:]) * dt
    else:
        inc = np.hypot(np.diff(x), np.diff(y))
    return np.asarray(np.r_[0.0, np.cumsum(np.where(inc > DEADBAND_M, inc, 0.0))])


def local_means(
    am: ArcModel, path: np.ndarray, offsets: np.ndarray, x: np.ndarray, y: np.ndarray,
    w: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Per update the weighted mean (K, 2) m of its particles near the decoded state (the mode
    the path follows, not the far part of a split cloud); the state's position if none."""
    out = np.column_stack([am.state_x[path], am.state_y[path]])
    for k in range(path.size):
        lo, hi = int(offsets[k]), int(offsets[k + 1])
        dx, dy = x[lo:hi] - out[k, 0], y[lo:hi] - out[k, 1]
        near = dx * dx + dy * dy < LOCAL_M * LOCAL_M
        ww = w[lo:hi] * near
        tot = float(ww.sum())
        if tot > 0:
            out[k] = (ww @ x[lo:hi] / tot, ww @ y[lo:hi] / tot)
    return out


def _fit(
    am: ArcModel, d: int, steps: list[int], o: np.ndarray, m: np.ndarray
) -> tuple[float, float]:
    """(odometry distance at the arc's start, at its end) from its updates' local means."""
    sx, sy = am.state_x[am.start[d]], am.state_y[am.start[d]]
    h = am.heading[d]
    ks = np.array(steps)
    s = (m[ks, 0] - sx) * np.cos(h) + (m[ks, 1] - sy) * np.sin(h)
    ok = o[ks]
    a = 1.0
    if ok.max() - ok.min() >= FIT_MIN_M and ks.size >= 4:
        a = float(np.clip(np.polyfit(ok, s, 1)[0], *SCALE))
    c = float(np.median(s - a * ok))
    return -c / a, (float(am.length[d]) - c) / a


def crossings(
    am: ArcModel,
    els: list[Element],
    p: np.ndarray,
    o_step: np.ndarray,
    delta: np.ndarray,
    means: np.ndarray,
) -> dict[int, float]:
    """The odometry distance of each node element of the walk (by element index), monotone."""
    fits = {
        i: _fit(am, e.id, e.steps, o_step, means)
        for i, e in enumerate(els)
        if e.kind == "arc" and len(e.steps) >= 2
    }
    out: dict[int, float] = {}
    for i, e in enumerate(els):
        if e.kind != "node":
            continue
        still = [
            k
            for k in e.steps
            if delta[k] < STILL_M or (k + 1 < delta.size and delta[k + 1] < STILL_M)
        ]
        if still:
            out[i] = float(np.median(o_step[still]))
            continue
        got, wt = 0.0, 0.0
        for j, end in ((i - 1, 1), (i + 1, 0)):
            if j in fits:
                n = len(els[j].steps)
                got += fits[j][end] * n
                wt += n
        if wt > 0:
            out[i] = got / wt
        elif np.isfinite(e.at):
            k = int(np.clip(np.searchsorted(p, e.at), 0, p.size - 1))
            out[i] = (
                float(np.interp(e.at, p, o_step))
                if p[0] <= e.at <= p[-1]
                else float(o_step[k] + e.at - p[k])
            )
    last = -np.inf
    for i in sorted(out):
        last = out[i] = max(out[i], last)
    return out


def crossing_times(t_od: np.ndarray, o_od: np.ndarray, on: float) -> tuple[int, int]:
    """(reached, left) the node at odometry distance ``on``, ns: a standstill near it, else
    the instant the odometry passed it."""
    lo = int(np.searchsorted(o_od, on - SNAP_M, side="left"))
    hi = int(np.searchsorted(o_od, on + SNAP_M, side="right"))
    if hi - lo >= 2:
        seg = o_od[lo:hi]
        flat = np.r_[False, np.diff(seg) == 0.0]
        best, b0, b1 = 0, -1, -1
        k = 1
        while k < seg.size:
            if flat[k]:
                j = k
                while j + 1 < seg.size and flat[j + 1]:
                    j += 1
                dur = int(t_od[lo + j] - t_od[lo + k - 1])
                if dur > best:
                    best, b0, b1 = dur, lo + k - 1, lo + j
                k = j + 1
            else:
                k += 1
        if best >= STILL_S * 1e9:
            return int(t_od[b0]), int(t_od[b1])
    t = int(np.interp(on, o_od, t_od.astype(np.float64)))
    i = int(np.searchsorted(o_od, on, side="left"))  # a plateau at on: its first and last sample
    j = int(np.searchsorted(o_od, on, side="right")) - 1
    if 0 <= i <= j < o_od.size and o_od[i] == on:
        return int(t_od[i]), int(t_od[j])
    return t, t


def drives(
    am: ArcModel,
    els: list[Element],
    node_o: dict[int, float],
    t_step: np.ndarray,
    t_od: np.ndarray,
    o_od: np.ndarray,
) -> list[Drive]:
    """The complete traversals of the walk (an arc between two node elements), in order."""
    times = {
        i: crossing_times(t_od, o_od, on)
        for i, on in node_o.items()
        if o_od[0] - SNAP_M <= on <= o_od[-1] + SNAP_M  # the odometry saw the robot there
    }
    out: list[Drive] = []
    prev_exit = -(2**62)
    for i in range(1, len(els) - 1):
        e = els[i]
        if e.kind != "arc" or (i - 1) not in times or (i + 1) not in times:
            continue
        entry = max(times[i - 1][1], prev_exit)
        exit_ = max(times[i + 1][0], entry)
        k0 = int(np.searchsorted(t_step, entry, side="left"))
        k1 = int(np.searchsorted(t_step, exit_, side="right")) - 1
        k0 = min(k0, t_step.size - 1)
        k1 = max(k1, k0)
        out.append(Drive(e.id, entry, exit_, k0, k1))
        prev_exit = exit_
    return out
