"""Benchmark of the cost lookup and the planner at the exposition world's size.

Run: .venv/bin/python bench/bench_costs.py [--situations 2000] [--baseline 200] [--plans 50]

Synthetic events for ~100 arcs of the exposition world (corridor 3 slow at night on the paper's
schedule, corridor 8 always slow, random obstacles, noise; 25-2,000 events per arc, plus 17 arcs
with too few events) are written as Hive partitions and trained with ``train_stage``
(pipeline.wiring.shells). Then, in the same run, for random situations:
(1) the weights of all arcs from the lookup (target: median < 1 ms) against calling every arc's
    scikit-learn tree (``predict`` on the encoded situation, category codes precomputed);
(2) one planning query (A*, lookup included) on the exposition map from C1 to the tour stops,
    against the same A* reading a dict of every arc's weight for every state's prior arc (how
    plans read the lookup before: one ``lookup.weights`` of all arcs per state); same routes.
Uses datasets/worlds/exposition.yaml when it exists, else wean-lobby (said in the output).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import polars as pl

from pipeline.core import paths, tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact, db
from pipeline.model.costs import CATEGORICAL, FEATURES, NUMERIC, CostLookup, Situation
from pipeline.model.planner import ArcWeights, Planner
from pipeline.model.settings import TrainingSettings
from pipeline.model.world import World, load_world
from pipeline.stages import train
from pipeline.wiring.shells import train_stage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine

START = datetime(2025, 6, 2, tzinfo=UTC)  # a Monday
DAYS = 14


def bench_world() -> tuple[World, str]:
    if (paths.WORLDS / "exposition.yaml").exists():
        return load_world("exposition"), "exposition"
    return load_world("wean-lobby"), "wean-lobby (exposition.yaml absent)"


def learned_arcs(world: World, rng: np.random.Generator) -> tuple[list[int], list[int]]:
    """~100 arcs that get trees (corridors 3 and 8 first, then others) and 17 sparse ones."""
    by_corr = sorted(world.arcs.values(), key=lambda a: (a.corridor not in ("3", "8"), a.id))
    ids = [a.id for a in by_corr if a.type != "door"]
    n = min(100, len(ids) - 17)
    return ids[:n], ids[n : n + 17]


def slowdown(world: World, arc: int, when: datetime) -> float:
    """The world's schedule at ``when`` on ``arc`` (the product of active rules)."""
    a = world.arcs[arc]
    s = 1.0
    for rule in world.schedule:
        if rule.area.contains(a) and rule.active(when):
            s *= rule.slowdown
    return s


def events(world: World, seed: int) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    dense, sparse = learned_arcs(world, rng)
    counts = {a: int(np.clip(rng.lognormal(5.8, 0.9), 25, 2000)) for a in dense}
    counts |= {a: int(rng.integers(3, 25)) for a in sparse}
    stops = list(world.tasks.stops)
    rows = []
    for arc, n in counts.items():
        days = rng.integers(DAYS, size=n)
        secs = rng.integers(86400, size=n)
        noise = rng.lognormal(0.0, 0.15, size=n)
        obstacle = np.where(rng.random(n) < 0.05, rng.uniform(1.5, 3.0, n), 1.0)
        speed = rng.uniform(30.0, 40.0, n)
        for k in range(n):
            when = START + timedelta(days=int(days[k]), seconds=int(secs[k]))
            weight = slowdown(world, arc, when) * noise[k] * obstacle[k]
            entry = int(when.timestamp() * 1e9)
            rows.append(
                {
                    "kind": "traversal",
                    "arc": arc,
                    "weight": float(weight),
                    "entry_step": 0,
                    "exit_step": 1,
                    "entry_ns": entry,
                    "exit_ns": entry + 10**9,
                    "duration_s": 1.0,
                    "ct_s": int(secs[k]),
                    "speed_cm_s": float(speed[k]),
                    "prior_arc": int(rng.integers(-1, 3)) + arc,
                    "goal": stops[k % len(stops)],
                    "year": when.year,
                    "month": when.month,
                    "date": when.day,
                    "day_of_week": (when.weekday() + 1) % 7,
                    "support": 1,
                    "support_share": 1.0,
                    "blame": "none",
                }
            )
    return pl.DataFrame(rows).sort("entry_ns")


def write_events(dp: DataPaths, df: pl.DataFrame, traces: int = 20) -> None:
    names = tables.schema("events").names
    df = df.with_columns(trace=pl.Series([f"b{i % traces:03d}" for i in range(df.height)]))
    for (trace,), part in df.group_by("trace", maintain_order=True):
        part = part.with_columns(event=pl.int_range(part.height, dtype=pl.Int32))
        tables.write_partition("events", dp.events, str(trace), part.select(names))
    compact.compact(dp)


def situations(world: World, n: int, seed: int) -> list[Situation]:
    rng = np.random.default_rng(seed)
    stops = list(world.tasks.stops)
    return [
        Situation(
            (
                START + timedelta(days=int(rng.integers(DAYS)), seconds=int(rng.integers(86400)))
            ).replace(tzinfo=None),
            float(rng.uniform(30.0, 40.0)),
            -1,
            stops[int(rng.integers(len(stops)))],
        )
        for _ in range(n)
    ]


class EveryPriorPlanner(Planner):
    """The planner reading ``situation_weights`` (a dict of every arc from ``lookup.weights``)
    once per state's prior arc: the baseline of (2)."""

    def __init__(self, world: World, lookup: CostLookup, speed_cm_s: float) -> None:
        super().__init__(world, lookup, speed_cm_s)
        self._prior_free = frozenset()

    def arc_weights(self, when: datetime, goal: str, prior_arc: int | None) -> ArcWeights:
        w, fb = self.situation_weights(when, goal, prior_arc)
        return ArcWeights(w.__getitem__, lambda arcs: {a: fb[a] for a in arcs if a in fb})


class SklearnBaseline:
    """Every arc's scikit-learn tree called on the situation (category codes precomputed)."""

    def __init__(self, fitted: dict[int, train.FittedTree]) -> None:
        self.trees = [
            (
                arc,
                f.model,
                {c: {v: float(i) for i, v in enumerate(f.categories[c])} for c in CATEGORICAL},
            )
            for arc, f in fitted.items()
        ]

    def weights(self, s: Situation) -> dict[int, float]:
        num = dict(zip(NUMERIC, s.numeric().tolist(), strict=True))
        out = {}
        for arc, model, ranks in self.trees:
            x = [num[f] if f in num else ranks[f].get(s.category(f), np.nan) for f in FEATURES]
            out[arc] = float(model.predict(np.array([x]))[0])
        return out


def timings(fn: object, items: list[Situation]) -> np.ndarray:
    out = np.empty(len(items))
    for i, s in enumerate(items):
        t0 = time.perf_counter()
        fn(s)  # type: ignore[operator]
        out[i] = time.perf_counter() - t0
    return out


def ms(t: np.ndarray) -> str:
    return f"median {np.median(t) * 1e3:.3f} ms, p95 {np.percentile(t, 95) * 1e3:.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--situations", type=int, default=2000)
    ap.add_argument("--baseline", type=int, default=200, help="situations for the sklearn loop")
    ap.add_argument("--plans", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(machine())
    world, label = bench_world()
    print(f"world: {label}: {len(world.nodes)} nodes, {len(world.arcs)} arcs")
    with tempfile.TemporaryDirectory() as tmp:
        dp = DataPaths(Path(tmp))
        df = events(world, args.seed)
        write_events(dp, df)
        t0 = time.perf_counter()
        result = train_stage(dp, TrainingSettings(min_events=25, seed=args.seed))
        fit_s = time.perf_counter() - t0
        print(
            f"train_stage: {df.height} events, {result.arcs_with_trees} trees, "
            f"{len(result.arcs_left_out)} arcs left out, {result.mean_nodes:.2f} nodes "
            f"({result.mean_leaves:.2f} leaves) per tree, events per arc "
            f"{result.events_min}/{result.events_mean:.0f}/{result.events_max} "
            f"(min/mean/max), {fit_s:.1f} s"
        )
        lookup = CostLookup.load(dp.costs)
        training = db.query(dp, "training_set", min_events=25, half_life_days=None)
        fitted = train.fit_all(training, one_se=False, seed=args.seed, folds=10)
    baseline = SklearnBaseline(fitted)
    arcs = sorted(world.arcs)
    items = situations(world, args.situations, args.seed + 1)
    for s in items[:50]:  # same answers before timing them (no fallbacks: -1 and tour goals)
        got = lookup.weights(s, arcs)
        want = baseline.weights(s)
        assert all(
            abs(got.weights[a] - w) < 1e-9 for a, w in want.items() if a not in got.fallbacks
        ), "lookup and trees disagree"
    timings(lambda s: lookup.weights(s, arcs), items[:100])  # warm-up
    t_lookup = timings(lambda s: lookup.weights(s, arcs), items)
    t_array = timings(lookup.weight_array, items)
    t_sklearn = timings(baseline.weights, items[: args.baseline])
    print(
        f"(1) weights of all {len(arcs)} arcs ({result.arcs_with_trees} trees, "
        f"{lookup.value.size} leaves), {len(items)} situations"
    )
    print(f"    lookup.weights (dict + fallback report): {ms(t_lookup)}")
    print(f"    lookup.weight_array (arrays only):        {ms(t_array)}")
    print(f"    every sklearn tree's predict ({args.baseline} situations): {ms(t_sklearn)}")
    print(
        f"    ratio of medians sklearn / lookup: {np.median(t_sklearn) / np.median(t_lookup):.0f}x"
        f"  (target: lookup median < 1 ms: {'met' if np.median(t_lookup) < 1e-3 else 'MISSED'})"
    )
    planner = Planner(world, lookup, speed_cm_s=35.0)
    every = EveryPriorPlanner(world, lookup, speed_cm_s=35.0)
    stops = list(world.tasks.stops)
    plans = [(stops[0], stops[1 + i % (len(stops) - 1)], items[i].when) for i in range(args.plans)]
    planner.plan(*plans[0])  # the search graphs of the stops, built once for both
    t_plan, t_every = np.empty(len(plans)), np.empty(len(plans))
    for i, (a, b, when) in enumerate(plans):
        t0 = time.perf_counter()
        plan = planner.plan(a, b, when)
        t_plan[i] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = every.plan(a, b, when)
        t_every[i] = time.perf_counter() - t0
        assert (plan.arcs, plan.weights, plan.fallbacks) == (ref.arcs, ref.weights, ref.fallbacks)
    free = len(planner._prior_free)
    print(
        f"(2) one planning query ({stops[0]} -> tour stops, lookup included), "
        f"{len(plans)} plans: {ms(t_plan)}; last: {len(plan.arcs)} arcs, "
        f"{plan.expected_s:.0f} s expected; {free} of {len(world.arcs)} arcs ignore the prior arc"
    )
    print(f"    every arc's weights per state's prior arc (same routes): {ms(t_every)}")
    print(
        f"    ratio of medians every-arc / planner: {np.median(t_every) / np.median(t_plan):.1f}x"
    )


if __name__ == "__main__":
    main()
