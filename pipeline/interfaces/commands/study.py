"""Commands that measure: ``eval`` (recovery against the truth), ``noise-curve``, ``learning``
(what the learned costs are worth) and ``loop`` (the learning loop)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core import paths
from pipeline.interfaces.commands.base import (
    Subparsers,
    command,
    data_paths,
    dump,
    jobs_option,
    keyed_report_options,
    merge_into,
)

__all__ = ["register"]


def _eval_options(p: argparse.ArgumentParser) -> None:
    keyed_report_options(p, "reports/recovery.json")
    jobs_option(p)
    p.add_argument(
        "--evidence",
        default="",
        help="bags: also score these Viterbi evidence modes (e.g. belief,hard,tempered,flat)",
    )


def _run_eval(args: argparse.Namespace) -> int:
    from pipeline.core.lock import data_lock
    from pipeline.studies.evaluate import evaluate_recovery

    dp = data_paths(args)
    # a reader: beside other readers, never beside a run rewriting the tables it reads
    with data_lock(dp.root, "sitcost eval", shared=True):
        report = evaluate_recovery(dp, jobs=args.jobs)
        if args.evidence:  # bags: the Viterbi evidence alternatives, measured side by side
            from pipeline.studies.evaluate import evidence_study

            modes = tuple(m for m in args.evidence.split(",") if m)
            report["evidence"] = evidence_study(dp, modes, jobs=args.jobs)
    if args.out:
        merge_into(Path(args.out), args.key or Path(args.data).name, report)
    print(dump(report))
    return 0


def _noise_curve_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--recipe", default="default", help="recipe whose runs to vary (default)")
    p.add_argument("--scales", default="1,1.5,2,3", help="noise scale factors (1,1.5,2,3)")
    p.add_argument("--traces", type=int, default=60, help="runs per scale (60)")
    p.add_argument(
        "--root",
        default=str(paths.REPO / "data"),
        help="where the datasets noise-<scale>/ go (data/)",
    )
    p.add_argument("--out", help="JSON report to add the curve to (e.g. reports/recovery.json)")
    jobs_option(p)


def _run_noise_curve(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.studies.evaluate import noise_curve

    scales = tuple(float(x) for x in args.scales.split(","))
    curve = noise_curve(
        Path(args.root), load_recipe(args.recipe), scales, args.traces, jobs=args.jobs
    )
    if args.out:
        merge_into(Path(args.out), "noise_curve", curve)
    print(dump(curve))
    return 0


def _learning_options(p: argparse.ArgumentParser) -> None:
    keyed_report_options(p, "reports/learning.json")
    p.add_argument("--tasks", type=int, default=2000, help="simulated tasks (2000)")
    p.add_argument("--repeats", type=int, default=2, help="runs of each task, other seeds (2)")
    p.add_argument(
        "--model-tasks", type=int, default=4000, help="tasks under the true model (4000)"
    )
    p.add_argument(
        "--curve-tasks", type=int, default=500, help="simulated tasks per curve point (500)"
    )
    p.add_argument(
        "--loop-recipe",
        help="also compare the planner modes in the learning loop, with this recipe's runs",
    )
    p.add_argument(
        "--loop",
        default="10,4,10",
        help="start traces, rounds, runs per round of that comparison (10,4,10)",
    )
    p.add_argument(
        "--curve",
        default="10,25,50,75,100,150",
        help="training-trace counts of the learning curve, besides all of them",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of splits and tasks (0)")
    jobs_option(p)


def _run_learning(args: argparse.Namespace) -> int:
    from pipeline.core.lock import data_lock
    from pipeline.studies.learning import learning_report

    curve = tuple(int(n) for n in args.curve.split(",")) if args.curve else ()
    command_line = (
        f"sitcost --data {args.data} learning --tasks {args.tasks} --repeats {args.repeats} "
        f"--model-tasks {args.model_tasks} --curve {args.curve} --curve-tasks "
        f"{args.curve_tasks} --seed {args.seed}"
    )
    loop = None
    if args.loop_recipe:
        from pipeline.model.datasets import load_recipe

        start, rounds, per_round = (int(x) for x in args.loop.split(","))
        loop = (load_recipe(args.loop_recipe), start, rounds, per_round)
        command_line += f" --loop-recipe {args.loop_recipe} --loop {args.loop}"
    dp = data_paths(args)
    # a reader of the dataset (the loop rounds run in a scratch root of their own)
    with data_lock(dp.root, "sitcost learning", shared=True):
        report = learning_report(
            dp,
            tasks=args.tasks,
            curve=curve,
            jobs=args.jobs,
            seed=args.seed,
            repeats=args.repeats,
            model_tasks=args.model_tasks,
            command=command_line,
            loop=loop,
            curve_tasks=args.curve_tasks,
        )
    if args.out:
        merge_into(Path(args.out), args.key or Path(args.data).name, report)
    print(dump(report))
    return 0


def _loop_options(p: argparse.ArgumentParser) -> None:
    from pipeline.model.planner import MODES

    p.add_argument("--recipe", required=True, help="the dataset's recipe (its world and times)")
    p.add_argument("--rounds", type=int, default=3, help="rounds (3)")
    p.add_argument("--per-round", type=int, default=20, help="new runs per round (20)")
    p.add_argument(
        "--mode",
        choices=tuple(MODES),
        default="mean",
        help="planner mode for the new runs (mean)",
    )
    jobs_option(p)


def _run_loop(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.studies.loop import learning_loop

    rounds = learning_loop(
        data_paths(args),
        load_recipe(args.recipe),
        args.rounds,
        args.per_round,
        jobs=args.jobs,
        mode=args.mode,
    )
    print(dump(rounds))
    return 0


def register(sub: Subparsers) -> None:
    """Add ``eval``, ``noise-curve``, ``learning`` and ``loop``."""
    command(
        sub,
        "eval",
        "recovery accuracy against the truth channel",
        _eval_options,
        _run_eval,
        reads_data=True,
    )
    command(
        sub,
        "noise-curve",
        "recovery accuracy against noise (scaled noise models)",
        _noise_curve_options,
        _run_noise_curve,
    )
    command(
        sub,
        "learning",
        "what the learned costs are worth -> learning.json",
        _learning_options,
        _run_learning,
        reads_data=True,
    )
    command(
        sub,
        "loop",
        "rounds of plan -> execute -> log -> learn -> update",
        _loop_options,
        _run_loop,
    )
