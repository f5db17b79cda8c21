"""Stage 3, traversals: Markov state paths -> planner arc-traversal events.

Each consecutive pair of states is expanded to elementary moves between adjacent cells; a move
lies on exactly one arc (the transition pins down the arc even where a node cell belongs to
several). Time at a node cell, which belongs to every arc that meets there, is split between the
arc left and the arc entered in proportion to their expected traversal times, except at the end
of a leg and at the start of a path: the stop at a leg's goal and the turn onto the next leg's
first arc (at a dead end, the turn-around) are the task's, not the arcs', and are charged to
neither (else an arc ending at a dead end is charged its goals' stops and turns). Visits that leave a
node and come back to it within a leg (a missed turn, a dead end) are detours, charged by the
blame policy. The same traversal found by several Viterbi paths becomes one event with a support.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
import polars as pl
import scipy.sparse as sp
from scipy.sparse.csgraph import shortest_path

from pipeline.core import tables
from pipeline.model import clock
from pipeline.model.pomdp import Model

MIN_OVERLAP = 0.5  # intersection over union of step intervals for two paths' traversals to agree


class Blame(StrEnum):
    """Who pays for a detour (paper section 3.3)."""

    PAST = "past"  # the arc before the detour
    NEXT = "next"  # the arc after it, as reached from the detour
    CONNECTION = "connection"  # the arc after it, as reached from the arc before (default)
    DIVERGENCE = "divergence"  # nobody: a separate recovery-cost event


@dataclass
class Visit:
    """One stay on one arc between two node passes."""

    arc: int
    u: int  # node index where it entered, -1 if it started inside the arc
    v: int  # node index where it left, -1 if it ended inside the arc
    entry_step: int
    exit_step: int
    time_s: float
    closed_s: float = 0.0  # time_s when it reached v, before its share of the dwell after it


@dataclass
class Traversal:
    """A complete traversal (or a recovery) with its time; features are added later."""

    kind: str
    arc: int
    entry_step: int
    exit_step: int
    time_s: float
    prior_arc: int
    blame: str


class CellRoutes:
    """Shortest cell paths between cells, for expanding jumps (e.g. naive argmax paths)."""

    def __init__(self, model: Model) -> None:
        rows, cols = np.nonzero(model.nbr >= 0)
        dst = model.nbr[rows, cols]
        n = model.n_cells
        self._graph = sp.csr_matrix((np.ones(rows.size), (rows, dst)), shape=(n, n))
        self._pred: dict[int, np.ndarray] = {}
        self.nbr = model.nbr

    def route(self, a: int, b: int) -> list[int]:
        """Cells from a to b inclusive along a shortest path ([a] if equal, [] if unreachable)."""
        if a == b:
            return [a]
        for h in range(self.nbr.shape[1]):  # the common cases: adjacent, or two cells ahead
            n1 = self.nbr[a, h]
            if n1 == b:
                return [a, b]
            if n1 >= 0 and self.nbr[n1, h] == b:
                return [a, int(n1), b]
        if a not in self._pred:
            _, pred = shortest_path(
                self._graph, indices=a, return_predecessors=True, unweighted=True
            )
            self._pred[a] = pred
        pred = self._pred[a]
        if pred[b] < 0:
            return []
        out = [b]
        while out[-1] != a:
            out.append(int(pred[out[-1]]))
        return out[::-1]


def visits(
    model: Model,
    routes: CellRoutes,
    states: np.ndarray,
    dt_s: np.ndarray,
    speed_cm_s: np.ndarray,
    resume: tuple[list[Visit], int] | None = None,
    legs: np.ndarray | None = None,
) -> list[Visit]:
    """The arc visits of a state path (one state per step), with the time spent on each, s.

    ``legs`` (the leg of each step): a node dwell between a visit entered in one leg and a
    visit opened in another is charged to neither, nor is a dwell before the path's first
    visit (see the module docstring); without it, only the latter.

    ``resume=(head, step)`` continues from another path's visits that are final up to a node
    arrival at ``step`` (see resume_point), where this path still agrees with it: only the
    steps after it are scanned.
    """
    cells = model.state_cell[np.asarray(states, dtype=np.int64)]
    out: list[Visit] = []
    cur: Visit | None = None
    pending_node_time = 0.0  # dwell at a node cell, shared between the visits around it
    pending_prev: Visit | None = None  # the visit that ended at that node
    first = 1
    if resume is not None:
        head, at = resume
        # only the last visit of the head still gets a share of the dwell after it: the
        # others are final and shared with the other path, the last is copied
        out = [*head[:-1], replace(head[-1], time_s=head[-1].closed_s)]
        pending_prev, first = out[-1], at + 1

    def expected(arc: int, step: int) -> float:
        return model.world.arcs[arc].length * 100.0 / max(float(speed_cm_s[step]), 1e-6)

    def open_visit(arc: int, u: int, step: int) -> Visit:
        nonlocal pending_node_time, pending_prev
        v = Visit(arc, u, -1, step, step, 0.0)
        # the goal's stop and the turn onto the next leg (or the path's first arc) are no arc's
        charged = pending_prev is not None and (
            legs is None or int(legs[pending_prev.entry_step]) == int(legs[step])
        )
        if pending_node_time > 0 and charged:
            assert pending_prev is not None
            e_prev, e_next = expected(pending_prev.arc, step), expected(arc, step)
            share = e_next / (e_prev + e_next)
            v.time_s += pending_node_time * share
            pending_prev.time_s += pending_node_time * (1.0 - share)
        pending_node_time, pending_prev = 0.0, None
        return v

    for k in range(first, cells.size):
        a, b = int(cells[k - 1]), int(cells[k])
        dt = float(dt_s[k])
        if a == b:
            if model.cell_node[b] >= 0:
                pending_node_time += dt
            elif cur is not None:
                cur.time_s += dt
                cur.exit_step = k
            else:
                cur = Visit(int(model.cell_arc[b]), -1, -1, k, k, dt)
            continue
        path = routes.route(a, b)
        if len(path) < 2:
            cur, pending_prev, pending_node_time = None, None, 0.0  # unreachable: break off
            continue
        share = dt / (len(path) - 1)
        for c1, c2 in itertools.pairwise(path):
            arc = model.arc_between(c1, c2)
            n1, n2 = int(model.cell_node[c1]), int(model.cell_node[c2])
            if n1 >= 0 or cur is None or cur.arc != arc:
                if cur is not None and cur.v < 0 and cur not in out:
                    out.append(cur)  # ended inside an arc (a jump): kept as partial
                cur = open_visit(arc, n1, k)
            cur.time_s += share
            cur.exit_step = k
            if n2 >= 0:
                cur.v = n2
                cur.closed_s = cur.time_s
                out.append(cur)
                pending_prev, cur = cur, None
    if cur is not None:
        out.append(cur)
    return out


def resume_point(path_visits: list[Visit], join_step: int) -> tuple[list[Visit], int] | None:
    """Where a path that agrees with this one up to ``join_step`` can resume scanning.

    The last node arrival at or before join_step after which no other visit starts in the
    same step; None if there is none.
    """
    for i in range(len(path_visits) - 1, -1, -1):
        v = path_visits[i]
        if (
            v.v >= 0
            and v.exit_step <= join_step
            and (i + 1 == len(path_visits) or path_visits[i + 1].entry_step > v.exit_step)
        ):
            return path_visits[: i + 1], v.exit_step
    return None


def traversals(
    path_visits: list[Visit], legs: np.ndarray, blame: Blame = Blame.CONNECTION
) -> list[Traversal]:
    """Complete traversals after detours are charged by the blame policy.

    Within a leg, visits that leave a node and return to it form a detour (loop erasure).
    """
    result: list[Traversal] = []
    prior = -1
    by_leg: dict[int, list[Visit]] = {}
    for v in path_visits:
        by_leg.setdefault(int(legs[v.entry_step]), []).append(v)
    for leg in sorted(by_leg):
        kept: list[tuple[Visit, float, int]] = []  # visit, extra detour time, detour last arc
        stack: list[int] = []  # node at which each kept visit ends (for loop erasure)
        start_node = -1
        extra, extra_last = 0.0, -1
        for v in by_leg[leg]:
            if v.u < 0 or v.v < 0:
                continue  # partial visit at the ends of the path
            if not kept and start_node < 0:
                start_node = v.u
            nodes = [start_node, *stack]
            if v.v in nodes:  # back at a node already passed: everything since is a detour
                j = len(nodes) - 1 - nodes[::-1].index(v.v)
                undone = kept[j:]
                loop = v.time_s + sum(t.time_s + x for t, x, _ in undone)
                del kept[j:], stack[j:]
                extra += loop
                extra_last = v.arc
                continue
            if extra > 0:
                kept.append((v, extra, extra_last))
                extra = 0.0
            else:
                kept.append((v, 0.0, -1))
            stack.append(v.v)
        for i, (v, detour, detour_last) in enumerate(kept):
            before = kept[i - 1][0].arc if i > 0 else prior
            time_s, this_prior, how = v.time_s, before, "none"
            if detour > 0:
                how = blame.value
                if blame is Blame.PAST and i > 0:
                    prev = result[-1]
                    prev.time_s += detour
                    prev.blame = how
                elif blame is Blame.NEXT:
                    time_s += detour
                    this_prior = detour_last
                elif blame is Blame.CONNECTION or (blame is Blame.PAST and i == 0):
                    time_s += detour
                elif blame is Blame.DIVERGENCE:
                    result.append(
                        Traversal(
                            "recovery",
                            before if before >= 0 else v.arc,
                            v.entry_step,
                            v.entry_step,
                            detour,
                            before,
                            how,
                        )
                    )
            result.append(
                Traversal(
                    "traversal",
                    v.arc,
                    v.entry_step,
                    v.exit_step,
                    time_s,
                    this_prior,
                    how if how != "past" else "none",
                )
            )
        if kept:
            prior = kept[-1][0].arc
    return result


def path_traversals(
    model: Model,
    routes: CellRoutes,
    states: np.ndarray,
    steps: pl.DataFrame,
    blame: Blame = Blame.CONNECTION,
) -> list[Traversal]:
    """Traversals of one state path covering steps 0..len(states)-1."""
    n = len(states)
    dt = steps["dt_s"].to_numpy()[:n]
    speed = steps["commanded_speed_cm_s"].to_numpy()[:n]
    legs = steps["leg"].to_numpy()[:n]
    return traversals(visits(model, routes, states, dt, speed, legs=legs), legs, blame)


def paths_traversals(
    model: Model,
    routes: CellRoutes,
    paths: list[np.ndarray],
    joins: list[int],
    steps: pl.DataFrame,
    blame: Blame = Blame.CONNECTION,
) -> list[list[Traversal]]:
    """Traversals of many Viterbi paths, each sharing its prefix up to joins[i] with path i-1.

    The same as path_traversals on every path, but each path's visits resume from the
    previous path's where they agree, so the cost grows with what differs.
    """
    dt = steps["dt_s"].to_numpy()
    speed = steps["commanded_speed_cm_s"].to_numpy()
    legs = steps["leg"].to_numpy()
    out: list[list[Traversal]] = []
    prev: list[Visit] | None = None
    for states, join in zip(paths, joins, strict=True):
        resume = resume_point(prev, join) if prev is not None and join >= 0 else None
        vs = visits(model, routes, states, dt, speed, resume, legs)
        out.append(traversals(vs, legs, blame))
        prev = vs
    return out


@dataclass(frozen=True)
class PathFound:
    """The traversals one Viterbi path found, with what the path is (id, end, confidence)."""

    path: int
    end_step: int
    end_prob: float
    traversals: list[Traversal]


@dataclass(frozen=True)
class Event:
    """A traversal found by one or more paths: ``support`` paths, ``share`` of those that could."""

    traversal: Traversal
    support: int
    share: float


def merge_paths(found: list[PathFound]) -> list[Event]:
    """One event per traversal found by several paths, with its support.

    Two paths' traversals of the same arc agree when their step intervals overlap by at least
    MIN_OVERLAP (IoU); the event keeps the traversal of the most confident path (highest end
    probability, then latest). ``share`` divides the support by the paths that reach past the
    traversal's exit step: a late traversal is found by fewer paths, not because it is doubtful.
    """
    order = sorted(found, key=lambda f: (-f.end_prob, -f.path))
    ends = np.sort(np.array([f.end_step for f in found], dtype=np.int64))
    events: list[tuple[Traversal, set[int]]] = []
    index: dict[tuple[str, int], list[int]] = {}
    for f in order:
        for t in f.traversals:
            slot = index.setdefault((t.kind, t.arc), [])
            for e in slot:
                rep, support = events[e]
                if f.path not in support and _iou(rep, t) >= MIN_OVERLAP:
                    support.add(f.path)
                    break
            else:
                slot.append(len(events))
                events.append((t, {f.path}))
    out = []
    for t, s in events:
        could = int(ends.size - np.searchsorted(ends, t.exit_step, side="left"))
        out.append(Event(t, len(s), min(1.0, len(s) / max(could, 1))))
    out.sort(
        key=lambda e: (
            e.traversal.entry_step,
            e.traversal.exit_step,
            e.traversal.arc,
            e.traversal.kind,
        )
    )
    return out


def _iou(a: Traversal, b: Traversal) -> float:
    lo, hi = max(a.entry_step, b.entry_step), min(a.exit_step, b.exit_step)
    inter = max(0, hi - lo + 1)
    union = (a.exit_step - a.entry_step + 1) + (b.exit_step - b.entry_step + 1) - inter
    return inter / union if union else 0.0


def runs_events(
    model: Model,
    routes: CellRoutes,
    runs: pl.DataFrame,
    paths: list[np.ndarray],
    steps: pl.DataFrame,
    blame: Blame = Blame.CONNECTION,
    tz: str | None = None,
) -> pl.DataFrame:
    """The events table of one trace from its Viterbi runs (table ``viterbi``) and their paths
    expanded to every step: each path's traversals, merged across paths."""
    info = runs.group_by("path", maintain_order=True).agg(
        pl.col("end_prob").first(), pl.col("end_step").first(), pl.col("join_step").first()
    )
    found = paths_traversals(model, routes, paths, info["join_step"].to_list(), steps, blame)
    merged = merge_paths(
        [
            PathFound(p, e, prob, trs)
            for p, e, prob, trs in zip(
                info["path"].to_list(),
                info["end_step"].to_list(),
                info["end_prob"].to_list(),
                found,
                strict=True,
            )
        ]
    )
    return events_table(model, steps, merged, tz)


def events_table(
    model: Model, steps: pl.DataFrame, merged: list[Event], tz: str | None = None
) -> pl.DataFrame:
    """The events table of one trace (schema ``events``), features averaged over each traversal.

    Time features (ct_s, year, month, date, day_of_week) are local in zone ``tz`` (default: the
    world's) at the midpoint of entry and exit.
    """
    t_ns = steps["t_ns"].to_numpy()
    zone = model.world.timezone if tz is None else tz
    mids = np.array(
        [
            (int(t_ns[max(e.traversal.entry_step - 1, 0)]) + int(t_ns[e.traversal.exit_step])) // 2
            for e in merged
        ],
        dtype=np.int64,
    )
    local = clock.local_fields(mids, zone)
    speed = steps["commanded_speed_cm_s"].to_numpy()
    goal = steps["goal"].to_list()
    rows: dict[str, list[object]] = {
        k: []
        for k in (
            "event",
            "kind",
            "arc",
            "weight",
            "entry_step",
            "exit_step",
            "entry_ns",
            "exit_ns",
            "duration_s",
            "ct_s",
            "speed_cm_s",
            "prior_arc",
            "goal",
            "year",
            "month",
            "date",
            "day_of_week",
            "support",
            "support_share",
            "blame",
        )
    }
    for i, ev in enumerate(merged):
        t = ev.traversal
        lo, hi = t.entry_step, t.exit_step
        entry_ns = int(t_ns[max(lo - 1, 0)])
        exit_ns = int(t_ns[hi])
        v = float(np.mean(speed[lo : hi + 1]))
        length = model.world.arcs[t.arc].length
        expected = length * 100.0 / max(v, 1e-6)
        for k, val in (
            ("event", i),
            ("kind", t.kind),
            ("arc", t.arc),
            ("weight", t.time_s / expected),
            ("entry_step", lo),
            ("exit_step", hi),
            ("entry_ns", entry_ns),
            ("exit_ns", exit_ns),
            ("duration_s", t.time_s),
            ("ct_s", int(local["time_of_day_s"][i])),
            ("speed_cm_s", v),
            ("prior_arc", t.prior_arc),
            ("goal", goal[lo]),
            ("year", int(local["year"][i])),
            ("month", int(local["month"][i])),
            ("date", int(local["date"][i])),
            ("day_of_week", int(local["day_of_week"][i])),
            ("support", ev.support),
            ("support_share", ev.share),
            ("blame", t.blame),
        ):
            rows[k].append(val)
    df = pl.DataFrame(
        rows, schema_overrides={"kind": pl.String, "goal": pl.String, "blame": pl.String}
    )
    out = pl.from_arrow(tables.conform("events", df))
    assert isinstance(out, pl.DataFrame)
    return out
