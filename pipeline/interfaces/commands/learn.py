"""Commands that learn and use the cost lookup: ``train``, ``costs`` (an arc's weight in a
situation) and ``plan`` (a route with default and learned costs)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict

from pipeline.core.errors import UsageError
from pipeline.core.store import Store
from pipeline.interfaces.args import positive_int, site_time
from pipeline.interfaces.commands.base import (
    Subparsers,
    command,
    data_root,
    dump,
    load_lookup,
    root_lock,
    scheduler_option,
    situation_options,
    speed_option,
    when_option,
    world_option,
)

__all__ = ["register"]


def _train_options(p: argparse.ArgumentParser) -> None:
    """Options of TrainingSettings (pipeline.model.settings), with its defaults."""
    from pipeline.model.settings import PRIORS, TrainingSettings

    default = TrainingSettings()
    p.add_argument(
        "--min-events",
        type=positive_int,
        default=default.min_events,
        help="arcs with fewer are left out",
    )
    p.add_argument("--one-se", action="store_true", help="prune by the one-standard-error rule")
    p.add_argument(
        "--half-life-days",
        type=float,
        default=default.half_life_days,
        help="weight older events less, halving every D days (default: all equal)",
    )
    p.add_argument(
        "--seed", type=int, default=default.seed, help=f"seed of the CV folds ({default.seed})"
    )
    p.add_argument(
        "--folds",
        type=positive_int,
        default=default.folds,
        help=f"cross-validation folds ({default.folds})",
    )
    p.add_argument(
        "--prior",
        choices=PRIORS,
        default=default.prior,
        help="arcs without a tree: their group's tree, shrunk (pooled) or weight 1.0 (flat)",
    )
    p.add_argument(
        "--cell-factors",
        action=argparse.BooleanOptionalAction,
        default=default.cell_factors,
        help="pooled: an arc's factor also per group leaf, shrunk by the group's spread there",
    )
    p.add_argument(
        "--group-goal",
        action=argparse.BooleanOptionalAction,
        default=default.group_goal,
        help="pooled: let group trees split on the goal (default: held constant)",
    )
    scheduler_option(p)


def _run_train(args: argparse.Namespace) -> int:
    from pipeline.formats.db import COSTS, lookup_fault
    from pipeline.model.settings import TrainingSettings
    from pipeline.wiring.shells import train_stage

    dp = data_root(args)
    settings = TrainingSettings(
        min_events=args.min_events,
        one_se=args.one_se,
        half_life_days=args.half_life_days,
        seed=args.seed,
        folds=args.folds,
        prior=args.prior,
        cell_factors=args.cell_factors,
        group_goal=args.group_goal,
    )
    with root_lock(dp, "sitcost train"):  # never beside a run rewriting events
        if isinstance(dp, Store):
            fault = lookup_fault(dp)
            if fault is not None:  # the views would refuse it; this training writes it again
                print(f"sitcost train: {dp.url_of(COSTS)}: {fault}: replaced", file=sys.stderr)
                dp.delete(COSTS)
        else:
            fault = lookup_fault(dp.costs)
            if fault is not None:
                print(f"sitcost train: {dp.costs}: {fault}: replaced", file=sys.stderr)
                dp.costs.unlink()
        if args.scheduler:
            from pipeline.wiring.cluster import train_on_cluster

            result = train_on_cluster(dp, args.scheduler, settings)
        else:
            result = train_stage(dp, settings)
    summary = {k: v for k, v in asdict(result).items() if k != "files"}
    summary["files"] = len(result.files)
    print(dump(summary))
    return 0


def _costs_options(p: argparse.ArgumentParser) -> None:
    situation_options(p)
    p.add_argument("--json", action="store_true", help="print JSON")


def _run_costs(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.model.costs import Situation

    dp = data_root(args)
    world = dataset_world(dp, args.world)
    when = site_time(args.when, world.timezone)
    s = Situation(when, args.speed, args.prior_arc, args.goal)
    got = load_lookup(dp).weights(s, sorted(world.arcs))
    if args.json:
        doc = {
            "weights": got.weights,
            "se": got.se,
            "levels": got.levels,
            "no_tree": got.no_tree,
            "fallbacks": got.fallbacks,
        }
        print(dump(doc))
        return 0
    print(f"{'arc':>5} {'type':<9} {'corridor':<8} {'weight':>7} {'se':>6} {'level':<8}  note")
    for arc, w in sorted(got.weights.items()):
        a = world.arcs[arc]
        note = (
            "not in the lookup: default"
            if arc in got.no_tree
            else "; ".join(got.fallbacks.get(arc, ()))
        )
        level = got.levels.get(arc, "default")
        print(
            f"{arc:>5} {a.type:<9} {a.corridor:<8} {w:7.3f} {got.se.get(arc, 0.0):6.3f} "
            f"{level:<8}  {note}"
        )
    return 0


def _plan_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("start", help="start node")
    p.add_argument("goal", help="goal node")
    when_option(p)
    speed_option(p)
    world_option(p)


def _run_plan(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.model.planner import Planner

    if args.start == args.goal:
        raise UsageError(f"start and goal are both {args.start!r}: nothing to plan")
    dp = data_root(args)
    world = dataset_world(dp, args.world)
    for node in (args.start, args.goal):
        if node not in world.nodes:
            known = sorted(world.nodes)
            raise UsageError(
                f"world {world.name} has no node {node!r} (nodes: {', '.join(known[:12])}"
                f"{' ...' if len(known) > 12 else ''})"
            )
    when = site_time(args.when, world.timezone)
    for name, lookup in (("default", None), ("learned", load_lookup(dp))):
        plan = Planner(world, lookup, args.speed).plan(args.start, args.goal, when)
        print(
            f"{name:>8}: {plan.expected_s:7.1f} s expected via arcs {' '.join(map(str, plan.arcs))}"
        )
    return 0


def register(sub: Subparsers) -> None:
    """Add ``train``, ``costs`` and ``plan``."""
    command(
        sub,
        "train",
        "fit one pruned regression tree per arc; write the lookup",
        _train_options,
        _run_train,
        reads_data=True,
    ).set_defaults(takes_store=True)
    command(
        sub,
        "costs",
        "learned weight of every arc in one situation",
        _costs_options,
        _run_costs,
        reads_data=True,
    ).set_defaults(takes_store=True)
    command(
        sub,
        "plan",
        "route with default and learned costs in one situation",
        _plan_options,
        _run_plan,
        reads_data=True,
    ).set_defaults(takes_store=True)
