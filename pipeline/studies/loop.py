"""The learning loop, as the paper's robot runs it each time it is idle (Table 1):
plan with the current costs -> execute in the simulator -> log -> ingest -> learn -> update.

Each round adds ``per_round`` runs of the recipe (numbered after its own traces) to the dataset,
planned with the lookup learned so far (in one of the planner's modes: ``mean``, ``cautious`` or
``explore``, pipeline.model.planner), then brings the per-trace stages and the trees up to date
with the old and new traces together, with the training settings the lookup was made with.
:func:`mode_rounds` runs the loop from the first traces of a dataset in a scratch copy, so that
the modes can be compared from the same start.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

from pipeline.core.paths import DataPaths
from pipeline.model.costs import CostLookup, TrainingSettings
from pipeline.model.datasets import Recipe, run_name, run_spec
from pipeline.model.planner import Planner
from pipeline.model.world import load_world
from pipeline.stages.train import TrainResult
from pipeline.wiring.run import Settings, process_traces, simulate_runs
from pipeline.wiring.shells import train_stage


def retrain(dp: DataPaths, settings: TrainingSettings | None) -> TrainResult:
    """The lookup retrained with the given settings (default: ``sitcost train``'s)."""
    return train_stage(dp, settings)


def loop_round(
    dp: DataPaths,
    recipe: Recipe,
    round_no: int,
    per_round: int,
    jobs: int = 1,
    settings: Settings | None = None,
    mode: str = "mean",
    training: TrainingSettings | None = None,
) -> dict[str, Any]:
    """One round: new runs planned with the current lookup, then process and retrain.

    ``training``: the settings to retrain with (default: those stored with the current lookup).
    """
    world = load_world(recipe.world)
    lookup = CostLookup.load(dp.costs) if dp.costs.exists() else None
    planner = Planner(world, lookup, mode=mode)
    first = recipe.n_traces + round_no * per_round
    todo = [
        replace(run_spec(recipe, i), trace=run_name(recipe, i))
        for i in range(first, first + per_round)
    ]
    files = simulate_runs(todo, dp.raw, jobs, plan_route=planner.plan_route)
    process_traces(
        dp, sorted(dp.raw.glob("*.mcap")), settings or Settings(), jobs=jobs, progress=False
    )
    result = retrain(dp, training or (lookup.settings if lookup else None))
    return {
        "round": round_no,
        "new_traces": len(files),
        "planned_with_learned_costs": lookup is not None,
        "mode": mode,
        "arcs_with_trees": result.arcs_with_trees,
        "mean_nodes": round(result.mean_nodes, 2),
    }


def learning_loop(
    dp: DataPaths,
    recipe: Recipe,
    rounds: int,
    per_round: int,
    jobs: int = 1,
    start_round: int | None = None,
    mode: str = "mean",
    training: TrainingSettings | None = None,
) -> list[dict[str, Any]]:
    """Several rounds; continues after the rounds already in the dataset by default."""
    if start_round is None:
        have = {p.stem for p in dp.raw.glob(f"{recipe.name}-*.mcap")}
        start_round = 0
        while run_name(recipe, recipe.n_traces + start_round * per_round) in have:
            start_round += 1
    out = []
    for r in range(start_round, start_round + rounds):
        out.append(loop_round(dp, recipe, r, per_round, jobs, mode=mode, training=training))
        print(f"round {r}: {out[-1]}", file=sys.stderr, flush=True)
    return out


def mode_rounds(
    source: DataPaths,
    scratch: DataPaths,
    recipe: Recipe,
    mode: str,
    start_traces: int,
    rounds: int,
    per_round: int,
    training: TrainingSettings,
    jobs: int = 1,
) -> Iterator[tuple[int, int, CostLookup]]:
    """The loop in ``mode`` from the first ``start_traces`` raw traces of ``source``, in a fresh
    ``scratch`` root: yields (round, traces, lookup) after training on the start and after
    every round."""
    if scratch.root.exists():
        shutil.rmtree(scratch.root)
    scratch.raw.mkdir(parents=True)
    for f in sorted(source.raw.glob(f"{recipe.name}-*.mcap"))[:start_traces]:
        shutil.copy2(f, scratch.raw / f.name)
    process_traces(
        scratch, sorted(scratch.raw.glob("*.mcap")), Settings(), jobs=jobs, progress=False
    )
    retrain(scratch, training)
    yield 0, start_traces, CostLookup.load(scratch.costs)
    for r in range(rounds):
        loop_round(scratch, recipe, r, per_round, jobs, mode=mode, training=training)
        yield r + 1, start_traces + (r + 1) * per_round, CostLookup.load(scratch.costs)
