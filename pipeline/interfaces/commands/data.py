"""Commands that make traces: ``traces`` (a recipe's trace ids) and ``simulate``."""

from __future__ import annotations

import argparse

from pipeline.interfaces.commands.base import Subparsers, command, data_paths, jobs_option

__all__ = ["register"]


def _recipe_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--recipe", required=True, help="recipe name (datasets/recipes/) or path")


def _run_traces(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe, runs

    for run in runs(load_recipe(args.recipe)):
        print(run.trace)
    return 0


def _simulate_options(p: argparse.ArgumentParser) -> None:
    _recipe_option(p)
    p.add_argument("--trace", action="append", help="only this trace id (repeatable)")
    jobs_option(p)
    p.add_argument("--force", action="store_true", help="rewrite traces that exist")


def _run_simulate(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.wiring.run import simulate_dataset

    simulate_dataset(
        load_recipe(args.recipe),
        data_paths(args).raw,
        traces=args.trace or None,
        jobs=args.jobs,
        force=args.force,
    )
    return 0


def register(sub: Subparsers) -> None:
    """Add ``traces`` and ``simulate``."""
    command(sub, "traces", "list the trace ids of a dataset recipe", _recipe_option, _run_traces)
    command(
        sub,
        "simulate",
        "simulate a recipe's runs into <data>/raw/*.mcap",
        _simulate_options,
        _run_simulate,
    )
