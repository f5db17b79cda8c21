"""The ``sitcost`` command: one subcommand per stage. The Makefile calls these; so can you.

Stage modules are imported inside each command so that ``--help`` and light commands start fast.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from pipeline import paths
from pipeline.errors import SitcostError

Handler = Callable[[argparse.Namespace], int]


def _dp(args: argparse.Namespace) -> paths.DataPaths:
    return paths.DataPaths(Path(args.data))


def cmd_traces(args: argparse.Namespace) -> int:
    from pipeline.datasets import load_recipe, runs

    for run in runs(load_recipe(args.recipe)):
        print(run.trace)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from pipeline.datasets import load_recipe
    from pipeline.run import simulate_dataset

    recipe = load_recipe(args.recipe)
    simulate_dataset(recipe, _dp(args).raw, traces=args.trace or None, jobs=args.jobs,
                     force=args.force)
    return 0


def _raw_files(args: argparse.Namespace) -> list[Path]:
    if args.files:
        return [Path(f) for f in args.files]
    return sorted(_dp(args).raw.glob("*.mcap"))


def _settings(args: argparse.Namespace) -> object:
    from pipeline.run import Settings
    from pipeline.traversals import Blame

    return Settings(threshold=args.threshold, blame=Blame(args.blame))


def cmd_process(args: argparse.Namespace) -> int:
    from pipeline.run import Settings, process_traces

    settings = _settings(args)
    assert isinstance(settings, Settings)
    ran = process_traces(_dp(args), _raw_files(args), settings, jobs=args.jobs)
    rejected = sum(m.status == "rejected" for m in ran)
    print(f"{len(ran)} stage runs, {rejected} rejected (see the rejects table)", file=sys.stderr)
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    """ingest / viterbi / traversals for named traces, regardless of freshness."""
    from pipeline.ingest import ingest_trace, trace_id
    from pipeline.run import Settings, traversals_stage, viterbi_stage

    dp = _dp(args)
    settings = _settings(args)
    assert isinstance(settings, Settings)
    for item in args.items:
        if args.stage == "ingest":
            m = ingest_trace(Path(item), dp)
        else:
            fn = viterbi_stage if args.stage == "viterbi" else traversals_stage
            m = fn(dp, trace_id(Path(item)), settings, "manual")
        print(f"{m.trace}: {m.stage} {m.status} {m.reason}".rstrip())
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from pipeline.evaluate import evaluate_recovery

    report = evaluate_recovery(_dp(args), out=Path(args.out) if args.out else None,
                               jobs=args.jobs)
    import orjson

    print(orjson.dumps(report, option=orjson.OPT_INDENT_2).decode())
    return 0


def _stage_options(p: argparse.ArgumentParser) -> None:
    from pipeline.traversals import Blame

    p.add_argument("--threshold", type=float, default=0.6,
                   help="Viterbi end steps: most likely state above this probability (0.6)")
    p.add_argument("--blame", choices=[b.value for b in Blame], default="connection",
                   help="who pays for a detour after a missed turn (connection)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitcost", description=__doc__)
    p.add_argument("--data", default=str(paths.default_root()),
                   help="data root of the dataset (default $SITCOST_DATA or data/default)")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("traces", help="list the trace ids of a dataset recipe")
    s.add_argument("--recipe", required=True, help="recipe name (datasets/recipes/) or path")
    s.set_defaults(fn=cmd_traces)

    s = sub.add_parser("simulate", help="simulate a recipe's runs into <data>/raw/*.mcap")
    s.add_argument("--recipe", required=True, help="recipe name (datasets/recipes/) or path")
    s.add_argument("--trace", action="append", help="only this trace id (repeatable)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes")
    s.add_argument("--force", action="store_true", help="rewrite traces that exist")
    s.set_defaults(fn=cmd_simulate)

    s = sub.add_parser("process", help="bring ingest, viterbi and traversals up to date")
    s.add_argument("files", nargs="*", help="MCAP files (default: every <data>/raw/*.mcap)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes")
    _stage_options(s)
    s.set_defaults(fn=cmd_process)

    for stage, what in (("ingest", "MCAP files"), ("viterbi", "trace ids"),
                        ("traversals", "trace ids")):
        s = sub.add_parser(stage, help=f"run the {stage} stage on {what}, even if up to date")
        s.add_argument("items", nargs="+", help=what)
        _stage_options(s)
        s.set_defaults(fn=cmd_stage, stage=stage)

    s = sub.add_parser("eval", help="recovery accuracy against the truth channel")
    s.add_argument("--out", help="write the JSON report here (e.g. reports/recovery.json)")
    s.add_argument("--jobs", type=int, default=1, help="worker processes")
    s.set_defaults(fn=cmd_eval)

    try:
        from pipeline.grid.cli import register
    except ImportError:
        pass
    else:
        register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    fn: Handler = args.fn
    try:
        return fn(args)
    except SitcostError as exc:
        print(f"sitcost: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sitcost: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
