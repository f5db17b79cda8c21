"""The true model: each arc's expected weight under the world's schedule, measured from the
truth channel, and the oracle planner that plans with it."""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np
import polars as pl

from pipeline.core.errors import SitcostError
from pipeline.model import clock, costs
from pipeline.model.planner import Planner
from pipeline.model.pomdp import FORWARD, Model
from pipeline.model.world import Rule, World
from pipeline.stages.traversals import CellRoutes
from pipeline.studies.evaluate import state_path_events


class OraclePlanner(Planner):
    """Plans with what the simulator really does: each arc's expected true weight given the
    schedule's active rules at that time (:class:`TrueModel`, from the truth channel).

    The schedule alone is no upper bound: an arc with turns or doors costs more than its
    length even when clear, and every learner sees that too.
    """

    def __init__(self, world: World, truth: TrueModel) -> None:
        super().__init__(world, None)
        self.truth = truth
        self._last: tuple[datetime, dict[int, float]] | None = None

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        # the weights depend on the time alone, and a plan asks once per prior arc it reaches
        if self._last is None or self._last[0] != when:
            self._last = (when, self.truth.weights(when))
        return self._last[1], {}


_Signature = frozenset[frozenset[int]]  # a cell's arcs, each as the indices of its rules


def _cell_signatures(world: World, model: Model) -> list[_Signature]:
    """Per cell, the schedule rules (indices) of each arc it belongs to: an interior cell is
    slowed by the product of its arc's active rules, a node cell by the least slowed of its
    arcs (simulate.Environment), so cells of one signature are always slowed alike."""
    rules = {
        a: frozenset(i for i, r in enumerate(world.schedule) if r.area.contains(arc))
        for a, arc in world.arcs.items()
    }
    ptr, idx = model.state_arc_ptr, model.state_arc_idx
    return [
        frozenset(rules[int(a)] for a in idx[ptr[s] : ptr[s + 1]])
        for s in model.cell_state_ptr[:-1].tolist()
    ]


def _signature_slowdown(world: World, sig: _Signature, active: tuple[bool, ...]) -> float:
    """The schedule's slowdown of a cell of signature ``sig`` while rules ``active`` hold."""
    if not sig:
        return 1.0
    return min(math.prod(world.schedule[i].slowdown for i in rules if active[i]) for rules in sig)


def active_rules(world: World, t_ns: np.ndarray) -> np.ndarray:
    """(n, R) bool: which schedule rules are active at each Unix UTC ns instant (Rule.active
    at the local time, vectorised)."""
    f = clock.local_fields(t_ns, world.timezone)
    tod = f["time_of_day_s"].astype(np.int64)
    weekday = (f["day_of_week"].astype(np.int64) + 6) % 7  # 0 = Monday, as Rule.days
    cols = [np.isin(weekday, r.days) & (r.start_s <= tod) & (tod < r.end_s) for r in world.schedule]
    return np.stack(cols, axis=1) if cols else np.zeros((len(tod), 0), dtype=bool)


@dataclass(eq=False)
class TrueModel:
    """The simulator's expected weight of every arc as a function of the schedule.

    A forward step takes its unslowed time x the slowdown of the cell it leaves; turns and
    stops are never slowed (simulate's step semantics). Each true traversal's weight is split
    along its steps: ``fixed`` (turns, stops, forward steps out of cells no rule covers) and,
    per cell signature g, the forward steps out of cells of g divided by the schedule slowdown
    they had. With the mean of each part over an arc's true traversals,
    weight(arc, when) = fixed + sum_g scaled[g] x slowdown of g at ``when``: the simulator's
    mean over those traversals (random obstacles averaged in as they fell), but for a junction
    where an obstructed arc meets a slowed one (a min of products, taken here as the schedule's
    alone). Arcs no true traversal covers get the default weight x the schedule's product.
    """

    world: World
    groups: list[_Signature]
    fixed: dict[int, float]
    scaled: dict[int, dict[int, float]]  # arc -> group index -> mean unslowed weight part
    _cache: dict[tuple[bool, ...], dict[int, float]] = field(default_factory=dict)

    def weights(self, when: datetime) -> dict[int, float]:
        """Every arc's expected true weight at local time ``when``."""
        active = tuple(r.active(when) for r in self.world.schedule)
        if active not in self._cache:
            slow = [_signature_slowdown(self.world, g, active) for g in self.groups]
            default = schedule_weights(self.world, when)
            self._cache[active] = {
                a: self.fixed[a] + sum(w * slow[g] for g, w in self.scaled[a].items())
                if a in self.fixed
                else costs.DEFAULT_WEIGHT * default[a]
                for a in self.world.arcs
            }
        return self._cache[active]


def _true_parts(
    world: World, model: Model, rows: dict[str, pl.DataFrame], groups: dict[_Signature, int]
) -> pl.DataFrame:
    """One trace's true traversals with their weight split into parts (see TrueModel): columns
    arc, weight (as simulated), part (-1 = fixed, else a group index of ``groups``, which
    grows as new signatures appear) and part_weight."""
    steps, states = rows["steps"], rows["truth"]["state"].to_numpy()
    sigs = _cell_signatures(world, model)
    group = np.array(
        [groups.setdefault(g, len(groups)) if any(g) else -1 for g in sigs], dtype=np.int64
    )
    dt = steps["dt_s"].to_numpy()
    t_ns = steps["t_ns"].to_numpy()
    forward = steps["action"].to_numpy() == FORWARD
    g_left = np.full(len(dt), -1, dtype=np.int64)  # the group of the cell step k leaves
    g_left[1:] = group[model.state_cell[states[:-1]]]
    forward[0] = False  # step 0 is the start's stop
    active = active_rules(world, np.concatenate([t_ns[:1], t_ns[:-1]]))  # at t_{k-1}
    by_group = {g: s for s, g in groups.items()}
    slow = np.ones(len(dt))
    for k in np.flatnonzero(forward & (g_left >= 0)).tolist():
        slow[k] = _signature_slowdown(world, by_group[int(g_left[k])], tuple(active[k].tolist()))
    parts = {-1: np.where(forward & (g_left >= 0), 0.0, dt)}
    for g in np.unique(g_left[forward & (g_left >= 0)]).tolist():
        parts[g] = np.where(forward & (g_left == g), dt / slow, 0.0)
    routes = CellRoutes(model)
    whole = state_path_events(model, states, steps, routes=routes).select("kind", "arc", "weight")
    out = []
    for part, part_dt in parts.items():
        ev = state_path_events(
            model, states, steps.with_columns(dt_s=pl.Series(part_dt)), routes=routes
        )
        if not ev["arc"].equals(whole["arc"]):
            raise SitcostError(f"{world.name}: a time split changed a trace's traversals")
        out.append(whole.with_columns(part=pl.lit(part, pl.Int64), part_weight=ev["weight"]))
    return pl.concat(out).filter(pl.col("kind") == "traversal").drop("kind")


def true_model(
    world: World, truth: Iterator[tuple[Model, dict[str, pl.DataFrame]]], origin: str
) -> TrueModel:
    """The TrueModel of a dataset's truth channel (evaluate.truth_rows of dataset ``origin``)."""
    groups: dict[_Signature, int] = {}
    parts = [_true_parts(world, model, rows, groups) for model, rows in truth]
    if not parts:
        raise SitcostError(f"{origin}: no trace has the truth channel: no oracle to compare")
    p = pl.concat(parts)
    n = p.filter(pl.col("part") == -1).group_by("arc").agg(pl.len().alias("n"))
    g = p.group_by("arc", "part").agg(pl.col("part_weight").sum()).join(n, on="arc")
    fixed = {a: 0.0 for a in n["arc"].to_list()}
    scaled: dict[int, dict[int, float]] = {a: {} for a in fixed}
    for arc, part, total, count in g.iter_rows():
        if part < 0:
            fixed[arc] = total / count
        else:
            scaled[arc][part] = total / count
    order = sorted(groups, key=groups.__getitem__)
    return TrueModel(world, order, fixed, scaled)


_RULE_ARCS: weakref.WeakKeyDictionary[World, list[tuple[Rule, tuple[int, ...]]]] = (
    weakref.WeakKeyDictionary()
)


def _rule_arcs(world: World) -> list[tuple[Rule, tuple[int, ...]]]:
    """Every schedule rule with the arcs of its area, in schedule order (computed once a world)."""
    got = _RULE_ARCS.get(world)
    if got is None:
        got = _RULE_ARCS[world] = [
            (rule, tuple(a.id for a in world.arcs.values() if rule.area.contains(a)))
            for rule in world.schedule
        ]
    return got


def schedule_weights(world: World, when: datetime) -> dict[int, float]:
    """The product of the schedule's active slowdowns on every arc at ``when``."""
    out = {a: 1.0 for a in world.arcs}
    for rule, arcs in _rule_arcs(world):
        if rule.active(when):
            for a in arcs:
                out[a] *= rule.slowdown
    return out
