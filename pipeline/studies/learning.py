"""What the learned costs are worth, measured: the figures of reports/learning.json.

- the paper's findings on the exposition world (corridor 3 by night, corridors 8 and 2, the cost
  of each corridor through a Wednesday) and its summary figures beside ours;
- situation matters: held-out traversals predicted by the trees against a per-arc mean and a
  per-arc hour-of-week mean;
- the planning benefit: tasks spread over the week as the robot's runs are, planned with default
  costs, the per-arc mean, the per-arc hour-of-week mean, the learned lookup (its three planner
  modes, and with the paper's flat prior) and an oracle that knows the true schedule; measured
  as simulated travel time (common random numbers: the same seed for every planner of a task)
  and as the routes' expected time under the true model, each planner's share of the oracle's
  improvement over default costs with a 95% bootstrap interval over tasks;
- the learning curve: the same with lookups trained on the first n traces.

Each part is a function returning a TypedDict; :class:`LearningReport` is their whole, and
reports/learning.json is its JSON serialisation (what the HTML report reads back).
"""

from __future__ import annotations

import math
import statistics
import sys
import time
import weakref
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from datetime import date, datetime, timedelta
from typing import Any, TypedDict, cast

import numpy as np
import polars as pl
import pyarrow as pa

from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.core.workers import parallel_map
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.model import clock, costs
from pipeline.model.costs import FEATURES, CostLookup, Situation, TrainingSettings
from pipeline.model.datasets import Recipe, RunSpec
from pipeline.model.planner import MODES, Planner
from pipeline.model.pomdp import FORWARD, Model
from pipeline.model.world import Rule, World
from pipeline.stages.simulate import run_draws, simulate_run
from pipeline.stages.train import FittedTree, fit_all, fit_lookup, leaf_rows
from pipeline.stages.traversals import CellRoutes
from pipeline.studies.evaluate import state_path_events, truth_rows
from pipeline.studies.loop import mode_rounds

FORMAT = "sitcost-learning/4"

# Haigh & Veloso section 6.1, for the side-by-side table.
PAPER = {
    "traces": 651,
    "traversals": 306_500,
    "arcs": 331,
    "doors": 116,
    "lobby_arcs": 32,
    "arcs_with_trees": 100,
    "arcs_left_out": 17,
    "events_min": 25,
    "events_mean": 3060,
    "events_max": 15_340,
    "mean_nodes": 6.9,
    "mean_leaves": 3.45,
}
CLOSE_TO_DEFAULT = 0.25  # |weight - 1| within this counts as "close to default"


# ----------------------------------------------------------------------------------- planners
class StaticPlanner(Planner):
    """Plans with one fixed weight per arc, whatever the situation (the per-arc mean)."""

    def __init__(self, world: World, weights: dict[int, float]) -> None:
        super().__init__(world, None)
        self.fixed = {a: weights.get(a, costs.DEFAULT_WEIGHT) for a in world.arcs}

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        return self.fixed, {}


class HourOfWeekPlanner(Planner):
    """Plans with each arc's mean weight in the hour of the week (the per-arc mean where that
    hour has no event): a situation-dependent baseline without trees."""

    def __init__(self, world: World, training: pl.DataFrame) -> None:
        super().__init__(world, None)
        means = arc_means(training)
        self.fixed = {a: means.get(a, costs.DEFAULT_WEIGHT) for a in world.arcs}
        g = hour_of_week_means(training)
        self.by_hour: dict[int, dict[int, float]] = {}
        for arc, how, w in g.iter_rows():
            self.by_hour.setdefault(int(how), {})[int(arc)] = float(w)
        self._merged: dict[int, dict[int, float]] = {}

    def situation_weights(
        self, when: datetime, goal: str, prior_arc: int | None
    ) -> tuple[dict[int, float], dict[int, tuple[str, ...]]]:
        how = ((when.weekday() + 1) % 7) * 24 + when.hour  # day_of_week 0 = Sunday
        got = self._merged.get(how)
        if got is None:  # asked once per prior arc a plan reaches: merged once an hour
            got = self._merged[how] = {**self.fixed, **self.by_hour.get(how, {})}
        return got, {}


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


Signature = frozenset[frozenset[int]]  # a cell's arcs, each as the indices of its rules


def cell_signatures(world: World, model: Model) -> list[Signature]:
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


def signature_slowdown(world: World, sig: Signature, active: tuple[bool, ...]) -> float:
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
    groups: list[Signature]
    fixed: dict[int, float]
    scaled: dict[int, dict[int, float]]  # arc -> group index -> mean unslowed weight part
    _cache: dict[tuple[bool, ...], dict[int, float]] = field(default_factory=dict)

    def weights(self, when: datetime) -> dict[int, float]:
        """Every arc's expected true weight at local time ``when``."""
        active = tuple(r.active(when) for r in self.world.schedule)
        if active not in self._cache:
            slow = [signature_slowdown(self.world, g, active) for g in self.groups]
            default = schedule_weights(self.world, when)
            self._cache[active] = {
                a: self.fixed[a] + sum(w * slow[g] for g, w in self.scaled[a].items())
                if a in self.fixed
                else costs.DEFAULT_WEIGHT * default[a]
                for a in self.world.arcs
            }
        return self._cache[active]


def true_parts(
    world: World, model: Model, rows: dict[str, pl.DataFrame], groups: dict[Signature, int]
) -> pl.DataFrame:
    """One trace's true traversals with their weight split into parts (see TrueModel): columns
    arc, weight (as simulated), part (-1 = fixed, else a group index of ``groups``, which
    grows as new signatures appear) and part_weight."""
    steps, states = rows["steps"], rows["truth"]["state"].to_numpy()
    sigs = cell_signatures(world, model)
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
        slow[k] = signature_slowdown(world, by_group[int(g_left[k])], tuple(active[k].tolist()))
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
    groups: dict[Signature, int] = {}
    parts = [true_parts(world, model, rows, groups) for model, rows in truth]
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


def rule_arcs(world: World) -> list[tuple[Rule, tuple[int, ...]]]:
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
    for rule, arcs in rule_arcs(world):
        if rule.active(when):
            for a in arcs:
                out[a] *= rule.slowdown
    return out


def lookup_from(fitted: dict[int, FittedTree]) -> CostLookup:
    """The cost lookup of trees fitted in memory, without priors (the paper's flat 1.0)."""
    rows = [r for arc, f in sorted(fitted.items()) for r in leaf_rows(arc, f)]
    return CostLookup(pa.Table.from_pylist(rows, schema=costs.leaf_schema()), "<in memory>")


def hour_of_week_means(training: pl.DataFrame) -> pl.DataFrame:
    """Per (arc, hour of week = day_of_week x 24 + hour) the sample-weighted mean weight."""
    return (
        training.with_columns(how=pl.col("day_of_week") * 24 + pl.col("ct_s") // 3600)
        .group_by("arc", "how")
        .agg(
            (
                (pl.col("weight") * pl.col("sample_weight")).sum() / pl.col("sample_weight").sum()
            ).alias("how_mean")
        )
        .sort("arc", "how")
    )


def arc_means(training: pl.DataFrame) -> dict[int, float]:
    """Per-arc sample-weighted mean weight: the situation-independent cost."""
    g = training.group_by("arc").agg(
        ((pl.col("weight") * pl.col("sample_weight")).sum() / pl.col("sample_weight").sum()).alias(
            "w"
        )
    )
    return dict(zip(g["arc"].to_list(), g["w"].to_list(), strict=True))


# ------------------------------------------------------------------------ situation matters
def split_traces(traces: list[str], holdout: float, seed: int) -> tuple[list[str], list[str]]:
    """A seeded split of trace ids into (train, held out)."""
    order = np.random.default_rng(seed).permutation(len(traces))
    n_out = max(1, round(len(traces) * holdout))
    held = sorted(traces[i] for i in order[:n_out])
    return sorted(set(traces) - set(held)), held


def _errors(pred: np.ndarray, y: np.ndarray) -> dict[str, float]:
    err = pred - y
    return {
        "mae": round(float(np.mean(np.abs(err))), 4),
        "rmse": round(float(np.sqrt(np.mean(err**2))), 4),
        "median_relative_error": round(float(np.median(np.abs(err) / y)), 4),
    }


def heldout_errors(
    training: pl.DataFrame,
    world: World,
    holdout: float = 0.2,
    seed: int = 0,
    folds: int = 10,
    settings: TrainingSettings | None = None,
) -> dict[str, Any]:
    """Errors on held-out traces' traversals: trees vs per-arc mean vs per-arc hour-of-week mean,
    and (with ``settings``) the lookup those settings train on the same traces (``lookup``:
    trees shrunk toward their groups).

    ``training``: sql/training_set.sql rows of every arc; arcs compared are those with a tree
    (at least ``min_events`` events in all traces), fitted on the training traces; weights compare as absolute error (MAE), squared (RMSE) and
    relative to the true weight (median).
    """
    fit_on, held = split_traces(sorted(training["trace"].unique().to_list()), holdout, seed)
    every = training.filter(pl.col("trace").is_in(fit_on))
    min_events = settings.min_events if settings else 1
    dense = training.filter(pl.len().over("arc") >= min_events)["arc"].unique().to_list()
    train = every.filter(pl.col("arc").is_in(dense))  # trees of the arcs that have one
    test = training.filter(pl.col("trace").is_in(held))
    fitted = fit_all(train, one_se=False, seed=seed, folds=folds)
    test = test.filter(pl.col("arc").is_in(list(fitted)))
    means = arc_means(train)
    how = hour_of_week_means(train)
    test = test.with_columns(how=pl.col("day_of_week") * 24 + pl.col("ct_s") // 3600).join(
        how, on=["arc", "how"], how="left"
    )
    tree_pred = np.empty(test.height)
    for (arc,), g in test.with_row_index("i").group_by("arc", maintain_order=True):
        tree_pred[g["i"].to_numpy()] = fitted[int(arc)].predict(g.select(FEATURES))
    y = test["weight"].to_numpy()
    mean_pred = np.array([means[a] for a in test["arc"].to_list()])
    how_pred = np.where(
        test["how_mean"].is_null().to_numpy(), mean_pred, test["how_mean"].fill_null(0.0).to_numpy()
    )
    out: dict[str, Any] = {
        "train_traces": len(fit_on),
        "heldout_traces": len(held),
        "heldout_traversals": int(test.height),
        "arcs": len(fitted),
    }
    preds: tuple[tuple[str, np.ndarray], ...] = (
        ("trees", tree_pred),
        ("arc_mean", mean_pred),
        ("hour_of_week_mean", how_pred),
    )
    if settings is not None:
        lookup = fit_lookup(every, world, replace(settings, folds=folds, seed=seed)).lookup()
        preds += (("lookup", lookup_predictions(lookup, test)),)
    for name, pred in preds:
        out[name] = _errors(pred, y)
    kind = np.array([world.arcs[a].type for a in test["arc"].to_list()])
    out["by_arc_type"] = {
        t: {
            "traversals": int((kind == t).sum()),
            **{n: _errors(p[kind == t], y[kind == t]) for n, p in preds},
        }
        for t in sorted(set(kind.tolist()))
    }
    base = out["arc_mean"]["rmse"]
    out["rmse_reduction_vs_arc_mean"] = round(1 - out["trees"]["rmse"] / base, 4) if base else 0
    if "lookup" in out:
        out["lookup_rmse_reduction_vs_arc_mean"] = (
            round(1 - out["lookup"]["rmse"] / base, 4) if base else 0
        )
    return out


def lookup_predictions(lookup: CostLookup, rows: pl.DataFrame) -> np.ndarray:
    """The lookup's weight for each event row, in its own situation (``lookup.weights(s,
    [arc])``: the arc's value in ``weight_array``, or the default weight with no rows or no
    leaf; read from the array, without a result for every arc per row)."""
    out = np.empty(rows.height)
    cols = ("arc", "year", "month", "date", "ct_s", "speed_cm_s", "prior_arc", "goal")
    index = lookup.arc_index
    for i, (arc, y, m, d, ct, speed, prior, goal) in enumerate(rows.select(cols).iter_rows()):
        j = index.get(int(arc))
        if j is None:
            out[i] = costs.DEFAULT_WEIGHT
            continue
        when = datetime(int(y), int(m), int(d)) + timedelta(seconds=int(ct))
        w = float(lookup.weight_array(Situation(when, float(speed), int(prior), str(goal)))[0][j])
        out[i] = costs.DEFAULT_WEIGHT if math.isnan(w) else w
    return out


# -------------------------------------------------------------------------- paper findings
def corridor_weights(
    lookup: CostLookup, world: World, when: datetime, speed_cm_s: float
) -> dict[str, float]:
    """Mean learned weight over each corridor's arcs that have a tree (goal, prior unknown)."""
    w = lookup.weights(Situation(when, speed_cm_s)).weights
    have = set(lookup.tree_arcs())
    by: dict[str, list[float]] = {}
    for arc in world.arcs.values():
        if arc.id in have and arc.type != "door":
            by.setdefault(arc.corridor, []).append(w[arc.id])
    return {c: round(statistics.fmean(v), 4) for c, v in sorted(by.items())}


def corridor_day(
    lookup: CostLookup, world: World, day: date, speed_cm_s: float, every_min: int = 15
) -> list[dict[str, Any]]:
    """Corridor costs through one day (the paper's figure 16), one row per time."""
    rows = []
    for k in range(24 * 60 // every_min):
        when = datetime.combine(day, datetime.min.time()) + timedelta(minutes=every_min * k)
        rows.append(
            {"time": when.strftime("%H:%M"), **corridor_weights(lookup, world, when, speed_cm_s)}
        )
    return rows


def first_weekday(start: date, weekday: int) -> date:
    """The first date on or after ``start`` with that weekday (0 = Monday)."""
    return start + timedelta(days=(weekday - start.weekday()) % 7)


def paper_findings(
    lookup: CostLookup, world: World, first_day: date, speed_cm_s: float
) -> dict[str, Any]:
    """The paper's situations and checks, on the first Tuesday/Wednesday of the data."""
    wed, tue = first_weekday(first_day, 2), first_weekday(first_day, 1)
    at_0105 = corridor_weights(
        lookup,
        world,
        datetime.combine(wed, datetime.min.time()) + timedelta(hours=1, minutes=5),
        speed_cm_s,
    )
    at_0945 = corridor_weights(
        lookup,
        world,
        datetime.combine(tue, datetime.min.time()) + timedelta(hours=9, minutes=45),
        speed_cm_s,
    )
    day = corridor_day(lookup, world, wed, speed_cm_s)
    out: dict[str, Any] = {
        "wednesday": wed.isoformat(),
        "tuesday": tue.isoformat(),
        "wednesday_0105": at_0105,
        "tuesday_0945": at_0945,
        "wednesday_table": day,
    }
    checks: dict[str, Any] = {}
    if "3" in at_0105 and "3" in at_0945:
        checks["corridor_3_expensive_wed_0105"] = bool(at_0105["3"] > 1.5 * at_0945["3"])
        checks["corridor_3_close_to_default_tue_0945"] = bool(
            abs(at_0945["3"] - 1.0) <= CLOSE_TO_DEFAULT
        )
    if day and "8" in day[0]:
        checks["corridor_8_always_above_default"] = bool(
            min(r["8"] for r in day) > 1.0 + CLOSE_TO_DEFAULT
        )
    if day and "2" in day[0]:
        checks["corridor_2_close_to_or_below_default"] = bool(
            max(r["2"] for r in day) <= 1.0 + CLOSE_TO_DEFAULT
        )
    out["checks"] = checks
    out["close_to_default_means"] = f"|weight - 1| <= {CLOSE_TO_DEFAULT}"
    return out


def schedule_findings(
    lookup: CostLookup, world: World, first_day: date, speed_cm_s: float
) -> list[dict[str, Any]]:
    """Per schedule rule: the learned weight of its area inside its window and 6 h away (or, if
    that is inside too, as for an all-day rule, at the same time on a day it does not hold),
    and for a rule of some days only, also at the same time on the next day it does not hold
    (``other_day``: what the day-of-week split learned)."""
    have = set(lookup.tree_arcs())
    out = []
    for rule in world.schedule:
        arcs = [
            a.id
            for a in world.arcs.values()
            if rule.area.contains(a) and a.id in have and a.type != "door"
        ]
        day = next(
            first_day + timedelta(days=d)
            for d in range(7)
            if (first_day + timedelta(days=d)).weekday() in rule.days
        )
        midnight = datetime.combine(day, datetime.min.time())
        inside = midnight + timedelta(seconds=(rule.start_s + rule.end_s) // 2)
        outside = inside + timedelta(hours=6) if inside.hour < 18 else inside - timedelta(hours=6)
        other = next(
            (inside + timedelta(days=d) for d in range(1, 7)
             if (inside + timedelta(days=d)).weekday() not in rule.days),
            None,
        )  # fmt: skip
        if rule.active(outside) and other is not None:
            outside = other
        row: dict[str, Any] = {
            "rule": rule.name,
            "slowdown": rule.slowdown,
            "arcs_with_trees": len(arcs),
        }
        times = [("inside", inside), ("outside", outside)]
        if other is not None:
            times.append(("other_day", other))
        for key, when in times:
            w = lookup.weights(Situation(when, speed_cm_s), arcs).weights if arcs else {}
            row[key] = {
                "when": when.isoformat(timespec="minutes"),
                "mean_weight": round(statistics.fmean(w.values()), 4) if w else None,
            }
        if row["inside"]["mean_weight"] and row["outside"]["mean_weight"]:
            row["ratio"] = round(row["inside"]["mean_weight"] / row["outside"]["mean_weight"], 3)
        out.append(row)
    return out


# ------------------------------------------------------------------------ planning benefit
@dataclass(frozen=True)
class Task:
    start: str
    goal: str
    when: datetime
    seed: int


def benefit_tasks(
    world: World,
    n: int,
    first_day: date,
    seed: int,
    repeats: int = 3,
    times: list[datetime] | None = None,
) -> list[Task]:
    """Tasks between the world's stops, at times spread over the week as the robot's runs are.

    A task's time is one of ``times`` (the dataset's run starts; default: 07:00-19:00 every
    day) moved into the week from ``first_day``, plus up to an hour. Each task is run
    ``repeats`` times with different seeds (consecutive in the list): one run's sensor noise,
    missed turns and random obstacles vary its travel time more than a route choice does. The
    first k tasks of a call with n > k are those of the call with k.
    """
    rng = np.random.default_rng(seed)
    stops = list(world.tasks.stops)
    week0 = datetime.combine(first_day, datetime.min.time())
    out: list[Task] = []
    for i in range(n):
        a, b = rng.choice(len(stops), size=2, replace=False)
        if times:
            t = times[int(rng.integers(len(times)))]
            offset = timedelta(
                days=(t.weekday() - first_day.weekday()) % 7,
                hours=t.hour,
                minutes=t.minute + int(rng.integers(60)),
            )
        else:
            offset = timedelta(days=int(rng.integers(7)), minutes=int(rng.integers(420, 1140)))
        when = week0 + offset
        out.extend(
            Task(stops[int(a)], stops[int(b)], when, (seed * 100_003 + i) * 16 + r)
            for r in range(repeats)
        )
    return out


Route = tuple[int, ...]
RunKey = tuple[int, Route]  # (seed, route): all a task run's travel time depends on
Controls = dict[str, tuple[np.ndarray, np.ndarray]]  # planner -> (control, expectation) per run


@dataclass(frozen=True)
class FixedRoute:
    """A RoutePlanner that drives one route, planned beforehand."""

    route: Route

    def __call__(self, world: World, start: str, goal: str, when: datetime) -> list[int]:
        return list(self.route)


_WORKER_WORLD: list[World] = []


def _set_world(world: World) -> None:
    _WORKER_WORLD[:] = [world]


def _route_travel(item: tuple[Task, Route]) -> float:
    task, route = item
    world = _WORKER_WORLD[0]
    run = RunSpec(
        trace="task",
        recipe="benefit",
        world=world.name,
        seed=task.seed,
        start=task.when,
        stops=(task.start, task.goal),
    )
    sim = simulate_run(run, plan_route=FixedRoute(route))
    return (sim.steps[-1].t_ns - sim.steps[0].t_ns) / 1e9


def planned_routes(planner: Planner, tasks: list[Task]) -> list[Route]:
    """Each task's route as the planner plans it at the task's start (a task's runs share it)."""
    return every_planned_route({"planner": planner}, tasks)["planner"]


PLAN_CHUNK = 25  # distinct tasks a worker plans per call (every_planned_route)
TaskKey = tuple[str, str, datetime]  # (start, goal, when): all a plan depends on
_WORKER_PLANNERS: list[dict[str, Planner]] = []


def _set_planners(planners: dict[str, Planner]) -> None:
    _WORKER_PLANNERS[:] = [planners]


def _plan_tasks(keys: list[TaskKey]) -> list[dict[str, Route]]:
    planners = _WORKER_PLANNERS[0]
    return [
        {k: tuple(p.plan(start, goal, when).arcs) for k, p in planners.items()}
        for start, goal, when in keys
    ]


def every_planned_route(
    planners: dict[str, Planner], tasks: list[Task], jobs: int = 1
) -> dict[str, list[Route]]:
    """planned_routes of every planner, in ``jobs`` processes (planning is deterministic: the
    same routes in any number). Each distinct task is planned by every planner in turn, so
    planners of one lookup in other modes meet its situations while the lookup still holds
    them (Planner.arc_weights)."""
    keys = list(dict.fromkeys((t.start, t.goal, t.when) for t in tasks))
    chunks = [keys[i : i + PLAN_CHUNK] for i in range(0, len(keys), PLAN_CHUNK)]
    got: dict[TaskKey, dict[str, Route]] = {}
    planned = parallel_map(
        _plan_tasks, chunks, jobs, initializer=_set_planners, initargs=(planners,)
    )
    for chunk, routes in zip(chunks, planned, strict=True):
        got.update(zip(chunk, routes, strict=True))
    _WORKER_PLANNERS.clear()  # (set here when jobs <= 1)
    return {k: [got[(t.start, t.goal, t.when)][k] for t in tasks] for k in planners}


def route_travel_times(
    world: World,
    tasks: list[Task],
    routes: dict[str, list[Route]],
    jobs: int,
    done: dict[RunKey, float] | None = None,
) -> dict[str, np.ndarray]:
    """Simulated travel time (s) of every task run on every planner's route.

    A run is a function of its seed and its route alone (one leg, planned once at its start),
    so planners that choose the same route for a task share one simulated run, and so do later
    calls given the same ``done`` (filled here): the same figures as simulating each planner's
    runs, at the cost of the distinct routes only.
    """
    done = {} if done is None else done
    todo: dict[RunKey, tuple[Task, Route]] = {}
    for rs in routes.values():
        for t, r in zip(tasks, rs, strict=True):
            if (t.seed, r) not in done:
                todo[(t.seed, r)] = (t, r)
    got = parallel_map(
        _route_travel,
        list(todo.values()),
        jobs,
        initializer=_set_world,
        initargs=(world,),
        chunksize=64,
    )
    done.update(zip(todo, got, strict=True))
    return {
        k: np.array([done[(t.seed, r)] for t, r in zip(tasks, rs, strict=True)])
        for k, rs in routes.items()
    }


def travel_times(planner: Planner, tasks: list[Task], jobs: int) -> np.ndarray:
    """Actual simulated travel time (s) of every task with the routes of this planner."""
    routes = {"planner": planned_routes(planner, tasks)}
    return route_travel_times(planner.world, tasks, routes, jobs)["planner"]


def model_times(planner: Planner, oracle: OraclePlanner, tasks: list[Task]) -> np.ndarray:
    """Expected travel time (s) of each task's route under the true model (the oracle's costs).

    No execution noise: it tells route choice apart from what one run happens to meet.
    """
    return np.array(
        [
            oracle.route_cost(planner.plan(t.start, t.goal, t.when).arcs, t.when, t.goal)
            for t in tasks
        ]
    )


def expected_slowdowns(world: World) -> dict[int, float]:
    """Each arc's expected random-obstacle slowdown in one run: ``count`` of the eligible arcs
    are drawn without replacement, each with a uniform slowdown (simulate.random_obstacles)."""
    ro = world.random_obstacles
    eligible = {a for a in world.arcs if not ro.exclude.contains(world.arcs[a])}
    p = min(ro.count, len(eligible)) / len(eligible) if eligible else 0.0
    extra = p * ((ro.slowdown[0] + ro.slowdown[1]) / 2 - 1.0)
    return {a: 1.0 + extra if a in eligible else 1.0 for a in world.arcs}


def route_controls(
    oracle: OraclePlanner, tasks: list[Task], routes: dict[str, list[Route]]
) -> Controls:
    """The control variate of every simulated run of every planner: (control, its expectation),
    in seconds (``routes``: each planner's route of each task run).

    The control is the run's route priced under the true model at the run's own speed draw and
    with its own random obstacles, both recomputed from the run's seed (simulate.run_draws); the
    expectation is the same route priced at the expected inverse speed (uniform draw:
    ln(hi/lo)/(hi-lo)) and the expected slowdowns. It is exact: both draws are independent of
    each other and of the route, and the cost is linear in each.
    """
    world = oracle.world
    lo, hi = world.robot.speed_cm_s
    inv_speed = math.log(hi / lo) / (hi - lo) if hi > lo else 1.0 / lo
    slow = expected_slowdowns(world)
    draws = {t.seed: run_draws(world, np.random.Generator(np.random.PCG64(t.seed))) for t in tasks}
    true_w: dict[datetime, dict[int, float]] = {}
    for t in tasks:
        if t.when not in true_w:
            true_w[t.when] = oracle.situation_weights(t.when, t.goal, None)[0]
    out: Controls = {}
    for k, rs in routes.items():
        control, expected = [], []
        for t, arcs in zip(tasks, rs, strict=True):
            d, w = draws[t.seed], true_w[t.when]
            metres = [world.arcs[a].length * 100.0 * w[a] for a in arcs]  # s at 1 cm/s
            fixed = sum(world.arcs[a].blockage * world.arcs[a].recovery_s for a in arcs)
            obstructed = sum(m * d.obstacles.get(a, 1.0) for m, a in zip(metres, arcs, strict=True))
            control.append(obstructed / d.speed_draw + fixed)
            expected.append(
                sum(m * slow[a] for m, a in zip(metres, arcs, strict=True)) * inv_speed + fixed
            )
        out[k] = (np.array(control), np.array(expected))
    return out


def captured(default: np.ndarray, learned: np.ndarray, oracle: np.ndarray) -> float | None:
    """Share of the oracle's improvement over default costs that ``learned`` achieves."""
    gain = float(default.mean() - oracle.mean())
    return round(float(default.mean() - learned.mean()) / gain, 4) if gain > 0 else None


class Share(TypedDict):
    """A share of the oracle's improvement and its 95% bootstrap interval (None: no gain)."""

    share: float | None
    ci95: list[float] | None


class Gain(TypedDict):
    """The oracle's mean improvement over default costs (seconds per task), its 95% bootstrap
    interval and its fraction of the default trip; ``resolved``: the interval lies above 0 and
    the gain is at least NEGLIGIBLE_GAIN of the trip (else every share is a ratio of noise)."""

    seconds: float
    ci95: list[float]
    of_trip: float
    resolved: bool


# Under the true model there is no run noise, so 6 ms of a 62 s trip (the depot) is "significant";
# a thousandth of a trip (60 ms a minute) changes no route choice worth a share.
NEGLIGIBLE_GAIN = 1e-3


class PlannerRow(TypedDict):
    planner: str
    mean_travel_s: float
    share: Share


class BenefitTable(TypedDict):
    """One measure of every planner: ``simulation`` (simulated runs) or ``true_model``."""

    measure: str
    tasks: int
    runs_per_task: int
    oracle_gain: Gain
    rows: list[PlannerRow]


class SituationRow(TypedDict):
    situation: str
    runs: int
    mean_travel_s: dict[str, float]


class Adjustment(TypedDict):
    """How the regression-adjusted simulation figures were estimated (see adjusted_rows)."""

    estimator: str
    beta: float  # the pooled regression slope of travel time on the control's deviation
    correlation: float  # of travel time and the control's deviation, within planners


class PlanningBenefit(TypedDict):
    simulation: BenefitTable
    simulation_adjusted: BenefitTable  # the same runs, regression-adjusted (adjusted_rows)
    adjustment: Adjustment
    true_model: BenefitTable
    by_situation: list[SituationRow]
    situation_dependent_share: Share  # learned over arc_mean, of oracle over arc_mean (sim)


class CurvePoint(TypedDict):
    traces: int
    arcs_with_trees: int
    arcs_pooled: int
    simulation: list[PlannerRow]
    simulation_adjusted: list[PlannerRow]
    true_model: list[PlannerRow]


class Summary(TypedDict):
    paper: dict[str, float]
    ours: dict[str, float]


class LoopPoint(TypedDict):
    """The learning loop in one planner mode: after a round, the mean-mode planner's share."""

    mode: str
    round: int
    traces: int
    arcs_with_trees: int
    true_model: Share


class LearningReport(TypedDict):
    format: str
    dataset: str
    world: str
    training: dict[str, Any]  # the TrainingSettings of the lookup measured
    summary: Summary
    findings: dict[str, Any]
    situation_matters: dict[str, Any]
    planning_benefit: PlanningBenefit
    learning_curve: list[CurvePoint]
    loop_modes: list[LoopPoint]  # empty unless asked for (``--loop-recipe``)
    command: str
    seconds: float


BOOTSTRAP = 1000  # resamples of the tasks for the intervals
ORDER = (
    "default",
    "arc_mean",
    "hour_of_week",
    "learned_flat",
    "learned",
    "cautious",
    "explore",
    "oracle",
)


def share_ci(
    default: np.ndarray,
    x: np.ndarray,
    oracle: np.ndarray,
    repeats: int,
    seed: int,
    baseline: np.ndarray | None = None,
) -> Share:
    """The share of (base - oracle) that (base - x) is, base = ``baseline`` or ``default``,
    with a 95% percentile interval from resampling tasks (their ``repeats`` runs together;
    the same resamples for every planner: common random numbers)."""
    base = default if baseline is None else baseline
    b, v, o = (a.reshape(-1, repeats).mean(axis=1) for a in (base, x, oracle))
    gain = float(b.mean() - o.mean())
    if gain <= 0:
        return {"share": None, "ci95": None}
    idx = np.random.default_rng(seed).integers(b.size, size=(BOOTSTRAP, b.size))
    bb, vb, ob = b[idx].mean(axis=1), v[idx].mean(axis=1), o[idx].mean(axis=1)
    ok = bb - ob > 0
    shares = (bb[ok] - vb[ok]) / (bb[ok] - ob[ok])
    lo, hi = np.percentile(shares, [2.5, 97.5]) if shares.size else (np.nan, np.nan)
    return {
        "share": round(float(b.mean() - v.mean()) / gain, 4),
        "ci95": [round(float(lo), 4), round(float(hi), 4)],
    }


def gain_ci(default: np.ndarray, oracle: np.ndarray, repeats: int, seed: int) -> Gain:
    """The oracle's gain over default costs with the task resamples of share_ci."""
    d, o = (a.reshape(-1, repeats).mean(axis=1) for a in (default, oracle))
    idx = np.random.default_rng(seed).integers(d.size, size=(BOOTSTRAP, d.size))
    gain = float(d.mean() - o.mean())
    return _gain(gain, d[idx].mean(axis=1) - o[idx].mean(axis=1), float(d.mean()))


def _gain(seconds: float, resampled: np.ndarray, trip: float) -> Gain:
    lo, hi = np.percentile(resampled, [2.5, 97.5])
    return {
        "seconds": round(seconds, 3),
        "ci95": [round(float(lo), 3), round(float(hi), 3)],
        "of_trip": round(seconds / trip, 5),
        "resolved": bool(lo > 0 and seconds >= NEGLIGIBLE_GAIN * trip),
    }


def benefit_rows(times: dict[str, np.ndarray], repeats: int, seed: int) -> list[PlannerRow]:
    """Every planner's mean time and share, in ORDER."""
    return [
        {
            "planner": k,
            "mean_travel_s": round(float(times[k].mean()), 2),
            "share": share_ci(times["default"], times[k], times["oracle"], repeats, seed),
        }
        for k in ORDER
        if k in times
    ]


ESTIMATOR = (
    "control variate: each run's travel time y minus beta x (c - E[c]), c = the run's route "
    "priced under the true model at the run's own speed and random obstacles (from its seed), "
    "E[c] = the same route at the expected speed and obstacles (exact), beta = the pooled "
    "within-planner regression slope of y on c - E[c], refitted in every bootstrap resample; "
    "unbiased for any fixed beta, since E[c - E[c]] = 0 run by run"
)


def adjusted_rows(
    times: dict[str, np.ndarray],
    controls: dict[str, tuple[np.ndarray, np.ndarray]],
    repeats: int,
    seed: int,
) -> tuple[list[PlannerRow], Adjustment, Gain]:
    """Every planner's regression-adjusted mean time and share (ESTIMATOR), in ORDER, and the
    oracle's adjusted gain, with the task resamples of share_ci (so the plain and adjusted
    intervals compare)."""
    names = [k for k in ORDER if k in times and k in controls]
    y = np.stack([times[k] for k in names]).reshape(len(names), -1, repeats)
    d = np.stack([controls[k][0] - controls[k][1] for k in names]).reshape(y.shape)
    # per planner and task, sums over its runs: any resample of tasks is a sum of these
    sums = {
        "y": y.sum(axis=2),
        "d": d.sum(axis=2),
        "yd": (y * d).sum(axis=2),
        "dd": (d * d).sum(axis=2),
        "yy": (y * y).sum(axis=2),
    }
    n_tasks = y.shape[1]
    idx = np.random.default_rng(seed).integers(n_tasks, size=(BOOTSTRAP, n_tasks))

    def estimate(pick: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(adjusted means (planners, B), beta (B,), correlation (B,)) over task resamples."""
        tot = {k: v[:, pick].sum(axis=-1) for k, v in sums.items()}  # (planners, B)
        runs = pick.shape[-1] * repeats
        cov = tot["yd"] - tot["y"] * tot["d"] / runs
        var_d = tot["dd"] - tot["d"] ** 2 / runs
        var_y = tot["yy"] - tot["y"] ** 2 / runs
        beta = cov.sum(axis=0) / np.maximum(var_d.sum(axis=0), 1e-12)
        corr = cov.sum(axis=0) / np.sqrt(np.maximum(var_d.sum(axis=0) * var_y.sum(axis=0), 1e-12))
        return (tot["y"] - beta * tot["d"]) / runs, beta, corr

    full, beta, corr = estimate(np.arange(n_tasks)[None, :])
    boot, _, _ = estimate(idx)
    col = {k: i for i, k in enumerate(names)}
    base, best = col["default"], col["oracle"]
    rows: list[PlannerRow] = []
    for k in names:
        m = full[:, 0]
        gain = float(m[base] - m[best])
        share: Share = {"share": None, "ci95": None}
        if gain > 0:
            ok = boot[base] - boot[best] > 0
            shares = (boot[base][ok] - boot[col[k]][ok]) / (boot[base][ok] - boot[best][ok])
            lo, hi = np.percentile(shares, [2.5, 97.5]) if shares.size else (np.nan, np.nan)
            share = {
                "share": round(float(m[base] - m[col[k]]) / gain, 4),
                "ci95": [round(float(lo), 4), round(float(hi), 4)],
            }
        rows.append({"planner": k, "mean_travel_s": round(float(m[col[k]]), 2), "share": share})
    adjustment: Adjustment = {
        "estimator": ESTIMATOR,
        "beta": round(float(beta[0]), 4),
        "correlation": round(float(corr[0]), 4),
    }
    trip = float(full[base, 0])
    return rows, adjustment, _gain(trip - float(full[best, 0]), boot[base] - boot[best], trip)


@dataclass(frozen=True)
class Study:
    """What every part of the report reads: the dataset, its world, events, truth and tasks."""

    dp: DataPaths
    world: World
    lookup: CostLookup
    settings: TrainingSettings
    events: pl.DataFrame  # sql/training_set.sql with min_events 1: every arc's traversals
    training: pl.DataFrame  # the arcs with trees
    oracle: OraclePlanner
    sim_tasks: list[Task]
    model_tasks: list[Task]
    repeats: int
    seed: int
    jobs: int
    first_day: date
    speed_cm_s: float
    runs: dict[RunKey, float] = field(default_factory=dict)  # simulated runs, shared (measure)


def lookup_planners(
    world: World, lookup: CostLookup, trees: dict[int, FittedTree]
) -> dict[str, Planner]:
    """The learned planners: the arcs' own trees alone (the paper: 1.0 without a tree), and the
    lookup in its three modes."""
    return {
        "learned_flat": Planner(world, lookup_from(trees)),
        "learned": Planner(world, lookup),
        "cautious": Planner(world, lookup, mode="cautious"),
        "explore": Planner(world, lookup, mode="explore"),
    }


def measure(
    study: Study, planners: dict[str, Planner]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], Controls]:
    """(simulated times, expected times under the true model, the simulated runs' controls) of
    every planner's routes (simulated runs shared through ``study.runs``; each planner plans a
    task once, for its runs and for the true model)."""
    sim_t, model_t = study.sim_tasks, study.model_tasks
    routes, model = {}, {}
    planned = every_planned_route(planners, sim_t + model_t, study.jobs)
    for k in planners:
        got = dict(zip(_keys(sim_t + model_t), planned[k], strict=True))
        routes[k] = [got[key] for key in _keys(sim_t)]
        model[k] = np.array(
            [
                study.oracle.route_cost(list(got[key]), t.when, t.goal)
                for t, key in zip(model_t, _keys(model_t), strict=True)
            ]
        )
    sim = route_travel_times(study.world, sim_t, routes, study.jobs, study.runs)
    return sim, model, route_controls(study.oracle, sim_t, routes)


def _keys(tasks: list[Task]) -> list[tuple[str, str, datetime]]:
    return [(t.start, t.goal, t.when) for t in tasks]


def planning_benefit(study: Study, trees: dict[int, FittedTree]) -> PlanningBenefit:
    """Every planner on the study's tasks, in the simulator and under the true model
    (``trees``: the arcs' own trees, for the paper's flat prior)."""
    w = study.world
    planners: dict[str, Planner] = {
        "default": Planner(w, None),
        "arc_mean": StaticPlanner(w, arc_means(study.training)),
        "hour_of_week": HourOfWeekPlanner(w, study.training),
        **lookup_planners(w, study.lookup, trees),
        "oracle": study.oracle,
    }
    sim, model, ctl = measure(study, planners)
    obstructed = np.array(
        [any(v > 1.0 for v in schedule_weights(w, t.when).values()) for t in study.sim_tasks]
    )
    by_situation: list[SituationRow] = [
        {
            "situation": name,
            "runs": int(mask.sum()),
            "mean_travel_s": {k: round(float(sim[k][mask].mean()), 2) for k in ORDER if k in sim},
        }
        for name, mask in (("schedule_active", obstructed), ("schedule_clear", ~obstructed))
        if mask.any()
    ]
    r, seed = study.repeats, study.seed
    adjusted, adjustment, adjusted_gain = adjusted_rows(sim, ctl, r, seed)
    return {
        "simulation": {
            "measure": "simulation",
            "tasks": len(study.sim_tasks) // r,
            "runs_per_task": r,
            "oracle_gain": gain_ci(sim["default"], sim["oracle"], r, seed),
            "rows": benefit_rows(sim, r, seed),
        },
        "simulation_adjusted": {
            "measure": "simulation_adjusted",
            "tasks": len(study.sim_tasks) // r,
            "runs_per_task": r,
            "oracle_gain": adjusted_gain,
            "rows": adjusted,
        },
        "adjustment": adjustment,
        "true_model": {
            "measure": "true_model",
            "tasks": len(study.model_tasks),
            "runs_per_task": 1,
            "oracle_gain": gain_ci(model["default"], model["oracle"], 1, seed),
            "rows": benefit_rows(model, 1, seed),
        },
        "by_situation": by_situation,
        "situation_dependent_share": share_ci(
            sim["default"], sim["learned"], sim["oracle"], r, seed, baseline=sim["arc_mean"]
        ),
    }


def learning_curve(study: Study, curve: tuple[int, ...], sim_tasks: int) -> list[CurvePoint]:
    """The benefit of lookups trained on the first n traces (same settings, same tasks; the
    first ``sim_tasks`` of the simulated ones)."""
    study = replace(study, sim_tasks=study.sim_tasks[: sim_tasks * study.repeats])
    traces = sorted(study.events["trace"].unique().to_list())
    default = Planner(study.world, None)
    base_sim, base_model, base_ctl = measure(study, {"default": default, "oracle": study.oracle})
    points: list[CurvePoint] = []
    for n in [c for c in curve if c < len(traces)] + [len(traces)]:
        print(f"learning curve: {n} traces...", file=sys.stderr, flush=True)
        subset = study.events.filter(pl.col("trace").is_in(traces[:n]))
        got = fit_lookup(subset, study.world, study.settings)
        dense = subset.filter(pl.len().over("arc") >= study.settings.min_events)
        planners = {
            "arc_mean": StaticPlanner(study.world, arc_means(dense)),
            **lookup_planners(study.world, got.lookup(), got.trees),
        }
        del planners["explore"]
        sim, model, ctl = measure(study, planners)
        sim.update(base_sim)
        model.update(base_model)
        ctl.update(base_ctl)
        points.append(
            {
                "traces": n,
                "arcs_with_trees": len(got.trees),
                "arcs_pooled": len(set(got.priors) - set(got.trees)),
                "simulation": benefit_rows(sim, study.repeats, study.seed),
                "simulation_adjusted": adjusted_rows(sim, ctl, study.repeats, study.seed)[0],
                "true_model": benefit_rows(model, 1, study.seed),
            }
        )
    return points


def loop_modes(
    study: Study,
    recipe: Recipe,
    modes: tuple[str, ...],
    start_traces: int,
    rounds: int,
    per_round: int,
) -> list[LoopPoint]:
    """The learning loop from the dataset's first traces in each mode (same runs: common random
    numbers), measured after every round by the share of the mean-mode planner under the true
    model: does exploring on purpose pay for itself?"""
    default = model_times(Planner(study.world, None), study.oracle, study.model_tasks)
    best = model_times(study.oracle, study.oracle, study.model_tasks)
    out: list[LoopPoint] = []
    for mode in modes:
        scratch = DataPaths(study.dp.root / "loop-study" / mode)
        for r, n, lookup in mode_rounds(
            study.dp,
            scratch,
            recipe,
            mode,
            start_traces,
            rounds,
            per_round,
            study.settings,
            study.jobs,
        ):
            print(f"loop {mode}: round {r}, {n} traces", file=sys.stderr, flush=True)
            got = model_times(Planner(study.world, lookup), study.oracle, study.model_tasks)
            out.append(
                {
                    "mode": mode,
                    "round": r,
                    "traces": n,
                    "arcs_with_trees": len(lookup.tree_arcs()),
                    "true_model": share_ci(default, got, best, 1, study.seed),
                }
            )
    return out


# -------------------------------------------------------------------------------- the report
def dataset_summary(
    dp: DataPaths, world: World, trees: dict[int, FittedTree], settings: TrainingSettings
) -> Summary:
    """The paper's section 6.1 figures and ours."""
    facts = db.query(dp, "dataset_facts")
    counts = db.query(dp, "arc_events", min_events=settings.min_events)
    ev = np.array([f.events for f in trees.values()]) if trees else np.zeros(1)
    ours = {
        "traces": int(facts["traces"][0]),
        "traversals": int(facts["traversals"][0]),
        "traversal_support": int(facts["support"][0]),
        "arcs": len(world.arcs),
        "doors": sum(a.type == "door" for a in world.arcs.values()),
        "lobby_arcs": sum(a.type == "lobby" for a in world.arcs.values()),
        "arcs_with_trees": len(trees),
        "arcs_left_out": int((~counts["kept"]).sum()),
        "events_min": int(ev.min()),
        "events_mean": round(float(ev.mean()), 1),
        "events_max": int(ev.max()),
        "mean_nodes": round(float(np.mean([f.n_nodes for f in trees.values()] or [0])), 2),
        "mean_leaves": round(float(np.mean([f.n_leaves for f in trees.values()] or [0])), 2),
    }
    return {"paper": dict(PAPER), "ours": ours}


def open_study(
    dp: DataPaths, tasks: int, model_tasks: int, repeats: int, seed: int, jobs: int
) -> Study:
    """Load the dataset, its lookup and truth, and draw the tasks."""
    world = dataset_world(dp)
    lookup = CostLookup.load(dp.costs)
    settings = lookup.settings or TrainingSettings()
    events = db.query(dp, "training_set", min_events=1, half_life_days=settings.half_life_days)
    training = events.filter(pl.len().over("arc") >= settings.min_events)
    facts = db.query(dp, "dataset_facts")
    first = clock.local_datetime(int(facts["first_ns"][0]), world.timezone).date()
    starts = [
        clock.local_datetime(ns, world.timezone)
        for ns in db.query(dp, "robot_starts")["start_ns"].to_list()
    ]
    sim_tasks = benefit_tasks(world, tasks, first, seed, repeats, starts)
    return Study(
        dp=dp,
        world=world,
        lookup=lookup,
        settings=settings,
        events=events,
        training=training,
        oracle=OraclePlanner(world, true_model(world, truth_rows(dp), str(dp.root))),
        sim_tasks=sim_tasks,
        model_tasks=benefit_tasks(world, model_tasks, first, seed, 1, starts),
        repeats=repeats,
        seed=seed,
        jobs=jobs,
        first_day=first,
        speed_cm_s=float(facts["mean_speed_cm_s"][0]),
    )


def report_findings(study: Study) -> dict[str, Any]:
    """The schedule's rules as learned, and the paper's checks on the exposition world."""
    lk, w, first, speed = study.lookup, study.world, study.first_day, study.speed_cm_s
    out: dict[str, Any] = {"schedule": schedule_findings(lk, w, first, speed)}
    if {"2", "3", "8"} <= {a.corridor for a in w.arcs.values()}:
        out["paper"] = paper_findings(lk, w, first, speed)
    return out


def learning_report(
    dp: DataPaths,
    tasks: int = 1000,
    curve: tuple[int, ...] = (10, 25, 50, 75, 100, 150),
    seed: int = 0,
    jobs: int = 1,
    repeats: int = 2,
    model_tasks: int | None = None,
    folds: int | None = None,
    command: str = "",
    loop: tuple[Recipe, int, int, int] | None = None,
    curve_tasks: int | None = None,
) -> LearningReport:
    """Every figure of the learning study for the dataset at dp (see the module docstring).

    ``tasks`` x ``repeats`` simulated runs per planner; ``model_tasks`` (default 4 x tasks)
    routes priced under the true model; the learning curve simulates the first ``curve_tasks``
    (default: all) of the tasks. ``loop``: (recipe, start traces, rounds, runs per
    round) of the learning loop compared across planner modes. The lookup's own training settings
    (models/costs.parquet) are used throughout; ``folds`` overrides its CV folds (tests)."""
    t0 = time.perf_counter()
    model_tasks = 4 * tasks if model_tasks is None else model_tasks
    study = open_study(dp, tasks, model_tasks, repeats, seed, jobs)
    if folds is not None:
        study = replace(study, settings=replace(study.settings, folds=folds))
    s = study.settings
    trees = fit_all(study.training, one_se=s.one_se, seed=s.seed, folds=s.folds)
    print("findings and held-out errors...", file=sys.stderr, flush=True)
    findings = report_findings(study)
    held = heldout_errors(study.events, study.world, seed=seed, folds=s.folds, settings=s)
    print(f"planning benefit on {tasks} x {repeats} runs...", file=sys.stderr, flush=True)
    benefit = planning_benefit(study, trees)
    points = learning_curve(study, curve, tasks if curve_tasks is None else curve_tasks)
    modes = loop_modes(study, *loop[:1], tuple(MODES), *loop[1:]) if loop else []
    return {
        "format": FORMAT,
        "dataset": str(dp.root),
        "world": study.world.name,
        "training": s.to_json(),
        "summary": dataset_summary(dp, study.world, trees, s),
        "findings": findings,
        "situation_matters": held,
        "planning_benefit": benefit,
        "learning_curve": points,
        "loop_modes": modes,
        "command": command,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def parse_report(doc: object, origin: str) -> LearningReport:
    """A learning.json entry as a LearningReport; SitcostError naming what is wrong."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SitcostError(f"{origin}: not a {FORMAT} learning report (rerun `make learning`)")
    missing = [k for k in LearningReport.__annotations__ if k not in doc]
    if missing:
        raise SitcostError(f"{origin}: learning report without {', '.join(missing)}")
    return cast(LearningReport, doc)
