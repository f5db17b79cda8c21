"""The planning benefit: every planner on the study's tasks, in the simulator and under the
true model; the learning curve; the learning loop per planner mode."""

from __future__ import annotations

import sys
from dataclasses import replace
from datetime import datetime

import numpy as np
import polars as pl

from pipeline.core.paths import DataPaths
from pipeline.model.datasets import Recipe
from pipeline.model.planner import Planner
from pipeline.stages.train import FittedTree, fit_lookup
from pipeline.studies.learning.baselines import (
    HourOfWeekPlanner,
    StaticPlanner,
    arc_means,
    lookup_planners,
)
from pipeline.studies.learning.context import Study
from pipeline.studies.learning.report import CurvePoint, LoopPoint, PlanningBenefit, SituationRow
from pipeline.studies.learning.stats import ORDER, adjusted_rows, benefit_rows, gain_ci, share_ci
from pipeline.studies.learning.tasks import (
    Controls,
    Task,
    every_planned_route,
    model_times,
    route_controls,
    route_travel_times,
)
from pipeline.studies.learning.truth import schedule_weights
from pipeline.studies.loop import mode_rounds


def measure(
    study: Study, planners: dict[str, Planner]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], Controls, dict[str, tuple[int, int]]]:
    """(simulated times, expected times under the true model, the simulated runs' controls,
    rerouted) of every planner's routes (simulated runs shared through ``study.runs``; each
    planner plans a task once, for its runs and for the true model). ``rerouted``: per planner,
    how many simulated and true-model tasks it routes otherwise than the ``default`` planner
    (empty without one)."""
    sim_t, model_t = study.sim_tasks, study.model_tasks
    routes, model, model_routes = {}, {}, {}
    planned = every_planned_route(planners, sim_t + model_t, study.jobs)
    for k in planners:
        got = dict(zip(_keys(sim_t + model_t), planned[k], strict=True))
        routes[k] = [got[key] for key in _keys(sim_t)]
        model_routes[k] = [got[key] for key in _keys(model_t)]
        model[k] = np.array(
            [
                study.oracle.route_cost(list(got[key]), t.when, t.goal)
                for t, key in zip(model_t, _keys(model_t), strict=True)
            ]
        )
    sim = route_travel_times(study.world, sim_t, routes, study.jobs, study.runs)
    rerouted: dict[str, tuple[int, int]] = {}
    if "default" in planners:
        first_runs = range(0, len(sim_t), study.repeats)  # a task's runs share its route
        rerouted = {
            k: (
                sum(routes[k][i] != routes["default"][i] for i in first_runs),
                sum(a != b for a, b in zip(model_routes[k], model_routes["default"], strict=True)),
            )
            for k in planners
        }
    return sim, model, route_controls(study.oracle, sim_t, routes), rerouted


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
    sim, model, ctl, rerouted = measure(study, planners)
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
            "rerouted": {k: s for k, (s, _) in rerouted.items()},
        },
        "simulation_adjusted": {
            "measure": "simulation_adjusted",
            "tasks": len(study.sim_tasks) // r,
            "runs_per_task": r,
            "oracle_gain": adjusted_gain,
            "rows": adjusted,
            "rerouted": {k: s for k, (s, _) in rerouted.items()},
        },
        "adjustment": adjustment,
        "true_model": {
            "measure": "true_model",
            "tasks": len(study.model_tasks),
            "runs_per_task": 1,
            "oracle_gain": gain_ci(model["default"], model["oracle"], 1, seed),
            "rows": benefit_rows(model, 1, seed),
            "rerouted": {k: m for k, (_, m) in rerouted.items()},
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
    base_sim, base_model, base_ctl, _ = measure(study, {"default": default, "oracle": study.oracle})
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
        sim, model, ctl, _ = measure(study, planners)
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
