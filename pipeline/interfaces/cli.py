"""The ``sitcost`` command: one subcommand per stage; the Makefile only wires them together."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

import pipeline
from pipeline.core import paths
from pipeline.core.errors import SitcostError, UsageError
from pipeline.interfaces.args import finite_positive, positive_int, probability_arg, when_arg

# What `sitcost --help` tells a user (the module docstring is for developers). Stage modules are
# imported inside each command so that --help and light commands start fast.
DESCRIPTION = """Learn where and when a robot's routes go slow, from its own execution logs, and
give its planner situation-dependent arc costs.

A dataset is one folder (--data): execution traces in raw/ (sitcost MCAP traces, ROS 2 bags),
the tables the stages make from them, and the learned cost lookup in models/. The usual order:
process (traces -> tables), train (tables -> lookup), then plan, costs, nav2, scene or report."""

EPILOG = """examples:
  sitcost --data data/mysite process --jobs 2
  sitcost --data data/mysite train
  sitcost --data data/mysite plan O1 O4 --when 2024-03-06T12:15
  sitcost --data data/mysite sql "select arc, avg(weight) from events group by arc"
'sitcost COMMAND --help' gives each command's options."""

Handler = Callable[[argparse.Namespace], int]


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``sitcost costs: argument --when: ...``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {' '.join(message.split())} (see --help)\n")


# ------------------------------------------------------------------ option values, checked
# commands that read an existing dataset: a data root that is not there is a typo, not empty
READS_DATA = frozenset(
    {
        "viterbi",
        "traversals",
        "eval",
        "train",
        "costs",
        "plan",
        "nav2",
        "scene",
        "learning",
        "report",
        "sql",
    }
)


def _dp(args: argparse.Namespace) -> paths.DataPaths:
    return paths.DataPaths(Path(args.data))


def cmd_traces(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe, runs

    for run in runs(load_recipe(args.recipe)):
        print(run.trace)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.wiring.run import simulate_dataset

    recipe = load_recipe(args.recipe)
    simulate_dataset(
        recipe, _dp(args).raw, traces=args.trace or None, jobs=args.jobs, force=args.force
    )
    return 0


def _raw_files(args: argparse.Namespace) -> list[Path] | list[str]:
    if args.files:
        files = [Path(f) for f in args.files]
        missing = [f for f in files if not f.exists()]
        if missing:
            raise UsageError(f"{missing[0]}: no such file")
        return files
    if not _dp(args).root.is_dir():
        raise UsageError(f"{_dp(args).root}: no such data root (give FILES, or --data)")
    from pipeline.wiring.run import raw_files

    return raw_files(_dp(args).raw)


def _settings(args: argparse.Namespace) -> object:
    from pipeline.stages.traversals import Blame
    from pipeline.wiring.run import Settings

    return Settings(threshold=args.threshold, blame=Blame(args.blame))


def cmd_process(args: argparse.Namespace) -> int:
    from pipeline.wiring.run import Settings, process_traces

    settings = _settings(args)
    assert isinstance(settings, Settings)
    if args.scheduler:
        from pipeline.wiring.cluster import process_traces_on_cluster

        files = [Path(f) for f in _raw_files(args)]
        ran = process_traces_on_cluster(_dp(args), files, settings, args.scheduler)
    else:
        ran = process_traces(_dp(args), _raw_files(args), settings, jobs=args.jobs)
    rejected = sum(m.status == "rejected" for m in ran)
    print(f"{len(ran)} stage runs, {rejected} rejected (see the rejects table)", file=sys.stderr)
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    """ingest / viterbi / traversals for named traces, regardless of freshness."""
    from pipeline.stages.ingest import ingest_trace, trace_id
    from pipeline.wiring.run import Settings, compact_tables
    from pipeline.wiring.shells import traversals_stage, viterbi_stage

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
    compact_tables(dp)
    return 0


def cmd_compact(args: argparse.Namespace) -> int:
    from pipeline.formats.compact import compact
    from pipeline.wiring.run import local_mapper

    res = compact(_dp(args), full=args.full, mapper=local_mapper(args.jobs))
    print(_dump({"version": res.version, "changed": res.changed, "leaves": res.leaves_written}))
    return 0


def _merge_into(path: Path, key: str, value: object) -> None:
    """Set ``key`` of the JSON object in ``path`` (created if absent), atomically."""
    import orjson

    from pipeline.core.atomic import write_json

    doc = orjson.loads(path.read_bytes()) if path.exists() else {}
    doc[key] = value
    write_json(path, doc)


def cmd_eval(args: argparse.Namespace) -> int:
    from pipeline.core.lock import data_lock
    from pipeline.studies.evaluate import evaluate_recovery

    # a reader: beside other readers, never beside a run rewriting the tables it reads
    with data_lock(_dp(args).root, "sitcost eval", shared=True):
        report = evaluate_recovery(_dp(args), jobs=args.jobs)
        if args.evidence:  # bags: the Viterbi evidence alternatives, measured side by side
            from pipeline.studies.evaluate import evidence_study

            modes = tuple(m for m in args.evidence.split(",") if m)
            report["evidence"] = evidence_study(_dp(args), modes, jobs=args.jobs)
    if args.out:
        _merge_into(Path(args.out), args.key or Path(args.data).name, report)
    print(_dump(report))
    return 0


def _keyed_report_options(s: argparse.ArgumentParser, example: str) -> None:
    """--out and --key of a command whose figures go under the dataset's key (_merge_into)."""
    s.add_argument("--out", help=f"JSON report to add this dataset's figures to (e.g. {example})")
    s.add_argument("--key", help="the dataset's key in that report (default: the data folder)")


def _dump(obj: object) -> str:
    """``obj`` as the project's JSON text (pipeline.core.atomic.json_bytes), without the
    final newline that print adds."""
    from pipeline.core.atomic import json_bytes

    return json_bytes(obj).decode().removesuffix("\n")


def cmd_train(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from pipeline.core.lock import data_lock
    from pipeline.model.settings import TrainingSettings
    from pipeline.wiring.shells import train_stage

    settings = TrainingSettings(
        min_events=args.min_events,
        one_se=args.one_se,
        half_life_days=args.half_life_days,
        seed=args.seed,
        folds=args.folds,
        prior=args.prior,
    )
    with data_lock(_dp(args).root, "sitcost train"):  # never beside a run rewriting events
        if args.scheduler:
            from pipeline.wiring.cluster import train_on_cluster

            result = train_on_cluster(_dp(args), args.scheduler, settings)
        else:
            result = train_stage(_dp(args), settings)
    summary = {k: v for k, v in asdict(result).items() if k != "files"}
    summary["files"] = len(result.files)
    print(_dump(summary))
    return 0


def _situation(args: argparse.Namespace) -> object:

    from pipeline.model.costs import Situation

    return Situation(args.when, args.speed, args.prior_arc, args.goal)


def cmd_costs(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.model.costs import CostLookup, Situation

    dp = _dp(args)
    world = dataset_world(dp, args.world)
    s = _situation(args)
    assert isinstance(s, Situation)
    got = CostLookup.load(dp.costs).weights(s, sorted(world.arcs))
    if args.json:
        doc = {
            "weights": got.weights,
            "se": got.se,
            "levels": got.levels,
            "no_tree": got.no_tree,
            "fallbacks": got.fallbacks,
        }
        print(_dump(doc))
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


def cmd_plan(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.model.costs import CostLookup
    from pipeline.model.planner import Planner

    if args.start == args.goal:
        raise UsageError(f"start and goal are both {args.start!r}: nothing to plan")
    dp = _dp(args)
    world = dataset_world(dp, args.world)
    for node in (args.start, args.goal):
        if node not in world.nodes:
            known = sorted(world.nodes)
            raise UsageError(
                f"world {world.name} has no node {node!r} (nodes: {', '.join(known[:12])}"
                f"{' ...' if len(known) > 12 else ''})"
            )
    when = args.when
    for name, lookup in (("default", None), ("learned", CostLookup.load(dp.costs))):
        plan = Planner(world, lookup, args.speed).plan(args.start, args.goal, when)
        print(
            f"{name:>8}: {plan.expected_s:7.1f} s expected via arcs {' '.join(map(str, plan.arcs))}"
        )
    return 0


def cmd_nav2(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.interfaces.nav2 import route_graph_geojson, write_route_graph
    from pipeline.model.costs import CostLookup, Situation

    missing = [o for o, v in (("--when", args.when), ("--out", args.out)) if v is None]
    if missing:
        raise UsageError(f"nav2: {' and '.join(missing)} required (or: sitcost nav2 windows)")
    dp = _dp(args)
    world = dataset_world(dp, args.world)
    s = _situation(args)
    assert isinstance(s, Situation)
    weights = CostLookup.load(dp.costs).weights(s, sorted(world.arcs)).weights
    graph = route_graph_geojson(world, weights, args.speed, args.frame, args.overridable)
    write_route_graph(Path(args.out), graph)
    n_nodes = sum(f["geometry"]["type"] == "Point" for f in graph["features"])
    print(f"wrote {args.out}: {n_nodes} nodes, {len(graph['features']) - n_nodes} directed edges")
    return 0


def cmd_scene(args: argparse.Namespace) -> int:
    from datetime import date

    from pipeline.formats.catalog import dataset_world
    from pipeline.interfaces.nav2 import scene_mcap, scene_messages
    from pipeline.model.costs import CostLookup

    dp = _dp(args)
    world = dataset_world(dp, args.world)
    try:
        day = date.fromisoformat(args.day)
    except ValueError:
        raise SitcostError(f"--day {args.day!r} is not YYYY-MM-DD") from None
    msgs = scene_messages(
        world, CostLookup.load(dp.costs), day, args.every, args.speed, args.goal, args.prior_arc
    )
    scene_mcap(Path(args.out), world, msgs)
    print(f"wrote {args.out}: {len(msgs)} scenes of {world.name} on {day} ({world.timezone})")
    return 0


# --- world: a world spec from a site's files ------------------------------------------------


def cmd_world_import(args: argparse.Namespace) -> int:
    from pipeline.core.atomic import write_atomic
    from pipeline.model.pomdp import compile_world
    from pipeline.model.site import import_site

    got = import_site(
        Path(args.graph),
        Path(args.map) if args.map else None,
        name=args.name,
        timezone=args.timezone,
        extra_path=Path(args.extra) if args.extra else None,
    )
    for warning in got.warnings:
        print(f"sitcost: warning: {warning}", file=sys.stderr)
    model = compile_world(got.world)
    write_atomic(Path(args.out), got.text.encode())
    w = got.world
    oneway = sum(a.oneway for a in w.arcs.values())
    print(
        f"wrote {args.out}: world {w.name}, {len(w.nodes)} nodes, {len(w.arcs)} arcs "
        f"({oneway} one-way), {model.n_cells} cells, {model.n_states} states",
        file=sys.stderr,
    )
    return 0


def _world_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    w = sub.add_parser("world", help="world specs from a site's files")
    wsub = w.add_subparsers(dest="world_command", required=True)
    s = wsub.add_parser(
        "import", help="a world spec from a nav2_route GeoJSON graph (and map-server map)"
    )
    s.add_argument("graph", help="nav2_route GeoJSON route graph")
    s.add_argument("--map", help="map-server map YAML (its PGM beside it)")
    s.add_argument("--timezone", help="the site's IANA time zone, e.g. Europe/Madrid (UTC)")
    s.add_argument("--name", help="world name (default: the graph file's stem without _graph)")
    s.add_argument(
        "--extra", help="YAML adding description, corridors, schedule, tasks, robot, noise"
    )
    s.add_argument("--out", required=True, help="world spec to write, datasets/worlds/<site>.yaml")
    s.set_defaults(fn=cmd_world_import)


def cmd_loop(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.studies.loop import learning_loop

    rounds = learning_loop(
        _dp(args),
        load_recipe(args.recipe),
        args.rounds,
        args.per_round,
        jobs=args.jobs,
        mode=args.mode,
    )
    print(_dump(rounds))
    return 0


def cmd_learning(args: argparse.Namespace) -> int:
    from pipeline.studies.learning import learning_report

    curve = tuple(int(n) for n in args.curve.split(",")) if args.curve else ()
    command = (
        f"sitcost --data {args.data} learning --tasks {args.tasks} --repeats {args.repeats} "
        f"--model-tasks {args.model_tasks} --curve {args.curve} --curve-tasks "
        f"{args.curve_tasks} --seed {args.seed}"
    )
    loop = None
    if args.loop_recipe:
        from pipeline.model.datasets import load_recipe

        start, rounds, per_round = (int(x) for x in args.loop.split(","))
        loop = (load_recipe(args.loop_recipe), start, rounds, per_round)
        command += f" --loop-recipe {args.loop_recipe} --loop {args.loop}"
    from pipeline.core.lock import data_lock

    # a reader of the dataset (the loop rounds run in a scratch root of their own)
    with data_lock(_dp(args).root, "sitcost learning", shared=True):
        report = learning_report(
            _dp(args),
            tasks=args.tasks,
            curve=curve,
            jobs=args.jobs,
            seed=args.seed,
            repeats=args.repeats,
            model_tasks=args.model_tasks,
            command=command,
            loop=loop,
            curve_tasks=args.curve_tasks,
        )
    if args.out:
        _merge_into(Path(args.out), args.key or Path(args.data).name, report)
    print(_dump(report))
    return 0


def _scheduler_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scheduler",
        help="run on a Dask cluster: local, local:N or tcp://host:8786 (default: this machine)",
    )


def _situation_options(p: argparse.ArgumentParser, when_required: bool = True) -> None:
    p.add_argument(
        "--when",
        required=when_required,
        type=when_arg,
        help="local time, ISO 8601 (2024-03-06T12:15)" + ("" if when_required else " (required)"),
    )
    p.add_argument("--speed", type=finite_positive, default=35.0, help="commanded speed, cm/s (35)")
    p.add_argument("--goal", help="goal node of the task (default: unknown)")
    p.add_argument("--prior-arc", type=int, help="arc just traversed (default: unknown)")
    p.add_argument("--world", help="which world, if the dataset has several")


def cmd_noise_curve(args: argparse.Namespace) -> int:
    from pipeline.model.datasets import load_recipe
    from pipeline.studies.evaluate import noise_curve

    scales = tuple(float(x) for x in args.scales.split(","))
    curve = noise_curve(
        Path(args.root), load_recipe(args.recipe), scales, args.traces, jobs=args.jobs
    )
    if args.out:
        _merge_into(Path(args.out), "noise_curve", curve)
    print(_dump(curve))
    return 0


def _stage_options(p: argparse.ArgumentParser) -> None:
    from pipeline.stages.traversals import Blame

    p.add_argument(
        "--threshold",
        type=probability_arg,
        default=0.6,
        help="Viterbi end steps: most likely state above this probability (0.6)",
    )
    p.add_argument(
        "--blame",
        choices=[b.value for b in Blame],
        default="connection",
        help="who pays for a detour after a missed turn (connection)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="sitcost",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"sitcost {pipeline.__version__}")
    p.add_argument(
        "--data",
        default=str(paths.default_root()),
        help="data root of the dataset (default $SITCOST_DATA or data/default)",
    )
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("traces", help="list the trace ids of a dataset recipe")
    s.add_argument("--recipe", required=True, help="recipe name (datasets/recipes/) or path")
    s.set_defaults(fn=cmd_traces)

    s = sub.add_parser("simulate", help="simulate a recipe's runs into <data>/raw/*.mcap")
    s.add_argument("--recipe", required=True, help="recipe name (datasets/recipes/) or path")
    s.add_argument("--trace", action="append", help="only this trace id (repeatable)")
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    s.add_argument("--force", action="store_true", help="rewrite traces that exist")
    s.set_defaults(fn=cmd_simulate)

    s = sub.add_parser("process", help="bring ingest, viterbi and traversals up to date")
    s.add_argument("files", nargs="*", help="MCAP files (default: every <data>/raw/*.mcap)")
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    _scheduler_option(s)
    _stage_options(s)
    s.set_defaults(fn=cmd_process)

    for stage, what in (
        ("ingest", "MCAP files"),
        ("viterbi", "trace ids"),
        ("traversals", "trace ids"),
    ):
        s = sub.add_parser(stage, help=f"run the {stage} stage on {what}, even if up to date")
        s.add_argument("items", nargs="+", help=what)
        _stage_options(s)
        s.set_defaults(fn=cmd_stage, stage=stage)

    s = sub.add_parser("compact", help="fold staging changes into the compacted layer")
    s.add_argument("--full", action="store_true", help="rebuild it from every staging partition")
    s.add_argument("--jobs", type=int, default=1, help="worker processes")
    s.set_defaults(fn=cmd_compact)

    s = sub.add_parser("eval", help="recovery accuracy against the truth channel")
    _keyed_report_options(s, "reports/recovery.json")
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    s.add_argument(
        "--evidence",
        default="",
        help="bags: also score these Viterbi evidence modes (e.g. belief,hard,tempered,flat)",
    )
    s.set_defaults(fn=cmd_eval)

    s = sub.add_parser("noise-curve", help="recovery accuracy against noise (scaled noise models)")
    s.add_argument("--recipe", default="default", help="recipe whose runs to vary (default)")
    s.add_argument("--scales", default="1,1.5,2,3", help="noise scale factors (1,1.5,2,3)")
    s.add_argument("--traces", type=int, default=60, help="runs per scale (60)")
    s.add_argument(
        "--root",
        default=str(paths.REPO / "data"),
        help="where the datasets noise-<scale>/ go (data/)",
    )
    s.add_argument("--out", help="JSON report to add the curve to (e.g. reports/recovery.json)")
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    s.set_defaults(fn=cmd_noise_curve)

    s = sub.add_parser("train", help="fit one pruned regression tree per arc; write the lookup")
    s.add_argument(
        "--min-events", type=positive_int, default=25, help="arcs with fewer are left out"
    )
    s.add_argument("--one-se", action="store_true", help="prune by the one-standard-error rule")
    s.add_argument(
        "--half-life-days",
        type=float,
        help="weight older events less, halving every D days (default: all equal)",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the CV folds (0)")
    s.add_argument("--folds", type=int, default=10, help="cross-validation folds (10)")
    s.add_argument(
        "--prior",
        choices=("pooled", "flat"),
        default="pooled",
        help="arcs without a tree: their group's tree, shrunk (pooled) or weight 1.0 (flat)",
    )
    _scheduler_option(s)
    s.set_defaults(fn=cmd_train)

    s = sub.add_parser("costs", help="learned weight of every arc in one situation")
    _situation_options(s)
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(fn=cmd_costs)

    s = sub.add_parser("plan", help="route with default and learned costs in one situation")
    s.add_argument("start", help="start node")
    s.add_argument("goal", help="goal node")
    s.add_argument("--when", required=True, type=when_arg, help="local time, ISO 8601")
    s.add_argument("--speed", type=finite_positive, default=35.0, help="commanded speed, cm/s (35)")
    s.add_argument("--world", help="which world, if the dataset has several")
    s.set_defaults(fn=cmd_plan)

    s = sub.add_parser("nav2", help="a situation's costs as a Nav2 route-server GeoJSON graph")
    _situation_options(s, when_required=False)  # `nav2 windows` takes a range instead
    s.add_argument("--out", help="output .geojson (required)")
    s.add_argument("--frame", default="map", help="frame of the node coordinates (map)")
    s.add_argument(
        "--overridable",
        action="store_true",
        help="let Nav2's edge scorer plugins re-score edges (default: use the file's cost)",
    )
    s.set_defaults(fn=cmd_nav2)
    from pipeline.interfaces.nav2_windows import register as register_nav2_windows

    register_nav2_windows(s)

    s = sub.add_parser(
        "scene", help="the route graph's learned costs through a day as a Foxglove MCAP scene"
    )
    s.add_argument("--day", required=True, help="local date at the site, YYYY-MM-DD")
    s.add_argument("--every", type=int, default=15, help="minutes between scenes (15)")
    s.add_argument("--speed", type=float, default=35.0, help="commanded speed, cm/s (35)")
    s.add_argument("--goal", help="goal node of the task (default: unknown)")
    s.add_argument("--prior-arc", type=int, help="arc just traversed (default: unknown)")
    s.add_argument("--world", help="which world, if the dataset has several")
    s.add_argument("--out", required=True, help="output .mcap")
    s.set_defaults(fn=cmd_scene)

    s = sub.add_parser("loop", help="rounds of plan -> execute -> log -> learn -> update")
    s.add_argument("--recipe", required=True, help="the dataset's recipe (its world and times)")
    s.add_argument("--rounds", type=int, default=3, help="rounds (3)")
    s.add_argument("--per-round", type=int, default=20, help="new runs per round (20)")
    s.add_argument(
        "--mode",
        choices=("mean", "cautious", "explore"),
        default="mean",
        help="planner mode for the new runs (mean)",
    )
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    s.set_defaults(fn=cmd_loop)

    s = sub.add_parser("learning", help="what the learned costs are worth -> learning.json")
    _keyed_report_options(s, "reports/learning.json")
    s.add_argument("--tasks", type=int, default=2000, help="simulated tasks (2000)")
    s.add_argument("--repeats", type=int, default=2, help="runs of each task, other seeds (2)")
    s.add_argument(
        "--model-tasks", type=int, default=4000, help="tasks under the true model (4000)"
    )
    s.add_argument(
        "--curve-tasks", type=int, default=500, help="simulated tasks per curve point (500)"
    )
    s.add_argument(
        "--loop-recipe",
        help="also compare the planner modes in the learning loop, with this recipe's runs",
    )
    s.add_argument(
        "--loop",
        default="10,4,10",
        help="start traces, rounds, runs per round of that comparison (10,4,10)",
    )
    s.add_argument(
        "--curve",
        default="10,25,50,75,100,150",
        help="training-trace counts of the learning curve, besides all of them",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of splits and tasks (0)")
    s.add_argument("--jobs", type=positive_int, default=1, help="worker processes")
    s.set_defaults(fn=cmd_learning)

    from pipeline.grid.cli import register as register_grid
    from pipeline.interfaces.report import register as register_report
    from pipeline.interfaces.sql_shell import register as register_sql

    _world_commands(sub)
    register_report(sub)
    register_sql(sub)
    register_grid(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print("sitcost: interrupted", file=sys.stderr)
        return 130
    fn: Handler = args.fn
    try:
        if args.command in READS_DATA and not Path(args.data).is_dir():
            raise UsageError(f"{args.data}: no such data root (--data, or $SITCOST_DATA)")
        return fn(args)
    except SitcostError as exc:
        print(f"sitcost: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, permission denied, ...: the machine's fault, not input
        where = f": {exc.filename}" if exc.filename else ""
        text = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
        print(f"sitcost: {text}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sitcost: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
