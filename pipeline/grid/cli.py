"""The ``grid`` command: list maps, run the benchmark protocol, print its summary, play one episode.

``register(sub)`` adds ``grid`` to the project's CLI as pipeline.interfaces.commands describes:
its subcommands and their options when ``grid`` is given, the testbed's modules when one runs.
``python -m pipeline.grid.cli`` runs it alone.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson

from pipeline.core.atomic import write_json
from pipeline.core.errors import SitcostError

if TYPE_CHECKING:
    from pipeline.grid.folders import GridPaths
    from pipeline.grid.maps import GridMap

__all__ = ["main", "parse_int_list", "parse_seeds", "register"]

DEFAULT_KS = "0,25,...,200"


def parse_int_list(text: str) -> list[int]:
    """Integers from ``1,2,5``, ``0,25,...,200`` (an arithmetic progression) or ``0:200:25``."""
    try:
        if ":" in text:
            a, b, *step = (int(v) for v in text.split(":"))
            return list(range(a, b + 1, step[0] if step else 1))
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if "..." in parts:
            i = parts.index("...")
            if i != 2 or len(parts) != 4:
                raise ValueError(text)
            a, b, c = int(parts[0]), int(parts[1]), int(parts[3])
            return list(range(a, c + 1, b - a))
        return [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected integers like 1,2,5 or 0,25,...,200 or 0:200:25"
        ) from None


def parse_seeds(text: str) -> list[int]:
    """Seeds: a count ``20`` (seeds 0..19) or a list/range as ``parse_int_list``."""
    if text.isdigit():
        return list(range(int(text)))
    return parse_int_list(text)


def parse_names(text: str) -> list[str]:
    from pipeline.grid.registry import planner_names

    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in planner_names()]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown planner(s) {', '.join(unknown) or '(none)'}; registered: "
            f"{', '.join(planner_names())}"
        )
    return names


SUMMARY_COLUMNS = (
    ("k", "K", "{:>4}"),
    ("planner", "planner", "{:<8}"),
    ("episodes", "n", "{:>5}"),
    ("success_rate", "success", "{:>7.3f}"),
    ("mean_steps", "steps", "{:>7.1f}"),
    ("optimal_share", "optimal", "{:>7.3f}"),
    ("decisions_per_s", "dec/s", "{:>8.0f}"),
    ("decisions_per_s_total", "dec/s+env", "{:>9.0f}"),
    ("expansions_per_decision", "exp/dec", "{:>7.1f}"),
    ("versus", "versus", "{:<8}"),
    ("fewer_share", "fewer", "{:>6.3f}"),
    ("equal_share", "equal", "{:>6.3f}"),
    ("more_share", "more", "{:>6.3f}"),
    ("both_failed_share", "bothfail", "{:>8.3f}"),
)


def summary_text(rows: Sequence[dict[str, Any]]) -> str:
    """The summary rows as a fixed-width text table."""
    widths = [len(spec.format(0 if "f" in spec else "")) for _, _, spec in SUMMARY_COLUMNS]
    head = "  ".join(t.rjust(w) for (_, t, _), w in zip(SUMMARY_COLUMNS, widths, strict=True))
    lines = [head]
    for r in rows:
        cells = []
        for (key, _, spec), w in zip(SUMMARY_COLUMNS, widths, strict=True):
            v = r.get(key)
            cells.append("-".rjust(w) if v is None else spec.format(v).rjust(w))
        lines.append("  ".join(cells))
    return "\n".join(lines)


def folders(args: argparse.Namespace) -> GridPaths:
    """The grid folders of the data root of this invocation (``--data``, else the default)."""
    from pipeline.grid.folders import grid_paths

    return grid_paths(getattr(args, "data", None))


def _or(value: str | None, default: Path) -> Path:
    return Path(value) if value else default


def command_line() -> str:
    """This invocation as ``sitcost grid ...`` (also when run as ``python -m pipeline.grid.cli``)."""
    argv = sys.argv[1:]
    if "grid" in argv:
        argv = argv[argv.index("grid") + 1 :]
    return " ".join(["sitcost", "grid", *argv])


def _maps(args: argparse.Namespace) -> list[GridMap]:
    from pipeline.grid.maps import select_maps

    return select_maps(args.maps, Path(args.maps_file))


def cmd_maps(args: argparse.Namespace) -> int:
    for m in _maps(args):
        h, w = m.shape
        print(f"{m.name:<28} {h:>4} x {w:<4} density {m.density:.3f}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from pipeline.grid.env import ENV_VERSION
    from pipeline.grid.protocol import run_protocol, summary
    from pipeline.grid.results import FORGETTING_RULE

    t0 = time.monotonic()
    maps = _maps(args)
    out = _or(args.out, folders(args).episodes)
    priors = _or(args.priors, folders(args).priors)
    ran = run_protocol(
        maps, args.seeds, args.k, args.planners, out, args.jobs, args.horizon, args.radius,
        priors=priors,
    )  # fmt: skip
    elapsed = time.monotonic() - t0
    rows = summary(out, args.planners)
    print(summary_text(rows))
    doc = {
        "command": command_line(),
        "maps": [m.name for m in maps],
        "seeds": [min(args.seeds), max(args.seeds), len(args.seeds)],
        "k": args.k,
        "planners": args.planners,
        "env_version": ENV_VERSION,
        "episodes_folder": str(out),
        "horizon": args.horizon,
        "radius": args.radius,
        "sastar_forgetting": FORGETTING_RULE,
        "episodes_run_now": ran,
        "elapsed_seconds_now": round(elapsed, 1),
        "jobs": args.jobs,
        "summary": rows,
    }
    if args.report:
        write_json(Path(args.report), doc, sort_keys=False)
        print(f"report: {args.report}", file=sys.stderr)
    return 0


def cmd_summary(args: argparse.Namespace) -> int:
    from pipeline.grid.protocol import summary

    print(summary_text(summary(_or(args.out, folders(args).episodes))))
    return 0


def cmd_episode(args: argparse.Namespace) -> int:
    from pipeline.grid.env import Instance
    from pipeline.grid.protocol import run_episode
    from pipeline.grid.tracing import record_episode

    maps = {m.name: m for m in _maps(args)}
    if args.map not in maps:
        raise SitcostError(f"no map {args.map!r} among --maps {args.maps}")
    instance = Instance(maps[args.map], args.seed, args.k)
    if args.trace:
        path = record_episode(
            instance, args.planner, Path(args.trace), horizon=args.horizon, radius=args.radius
        )
        print(f"trace: {path}", file=sys.stderr)
        return 0
    row = run_episode(instance, args.planner, args.horizon, args.radius)
    print(orjson.dumps(row).decode())
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    from pipeline.grid.env import ENV_VERSION
    from pipeline.grid.learned import learn_priors, learning_traces
    from pipeline.grid.maps import select_maps

    maps = _maps(args)
    where = folders(args)
    root = _or(args.data_root, where.learned_data)
    raw = root / "raw"
    learning_traces(maps, args.seeds, args.k, raw, args.planner, args.jobs)
    every = {m.name: m for m in select_maps("all", Path(args.maps_file))} | {
        m.name: m for m in maps
    }
    traces = sorted(raw.glob("grid-*.mcap"))
    out = _or(args.out, where.priors)
    info = learn_priors(traces, list(every.values()), root, out, args.jobs)
    info = {"command": command_line(), "env_version": ENV_VERSION,
            "maps": [m.name for m in maps], "seeds": [min(args.seeds), max(args.seeds),
            len(args.seeds)], "k": args.k, "planner": args.planner, **info}  # fmt: skip
    write_json(_or(args.info, where.learned_info), info, sort_keys=False)
    print(orjson.dumps(info).decode())
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from pipeline.grid.results import build_report

    where = folders(args)
    sections = {name: _or(getattr(args, name), where.evaluation(name)) for name, _ in SECTIONS}
    doc = build_report(
        sections, _or(args.tuning, where.tuning), _or(args.learned_info, where.learned_info),
        args.planners, args.headline, bench=Path(args.bench),
    )  # fmt: skip
    write_json(Path(args.report), doc, sort_keys=False)
    for row in doc.get("target_check", []):
        print(orjson.dumps(row).decode())
    print(f"report: {args.report}", file=sys.stderr)
    return 0


SECTIONS = (
    ("test", "of the headline planners on the test maps"),
    ("ablations", "of the ablation planners on the test maps"),
    ("train", "on training maps"),
    ("procedural", "on procedural maps"),
)  # the report's evaluations: --<name> options of ``grid report``


def _map_options(p: argparse.ArgumentParser, default: str) -> None:
    from pipeline.grid.maps import SCALED_MAPS

    p.add_argument(
        "--maps",
        default=default,
        help="test (the study's 28 test maps), train (the other 113), all, a comma list of names, "
        "random:<H>x<W>:<density>:<count>[:<seed>], or a folder of MovingAI .map files",
    )
    p.add_argument(
        "--maps-file",
        default=str(SCALED_MAPS),
        help="YAML file of scaled maps (name -> rows of . and #) (default: %(default)s)",
    )


def _episode_options(p: argparse.ArgumentParser) -> None:
    from pipeline.grid.env import HORIZON, RADIUS

    p.add_argument("--horizon", type=int, default=HORIZON, help="T_max (default: %(default)s)")
    p.add_argument(
        "--radius", type=int, default=RADIUS, help="window radius R (default: %(default)s)"
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``grid`` command; its subcommands come when it is given (``add_options``)."""
    grid = sub.add_parser("grid", help="stochastic grid testbed", description=__doc__)
    grid.set_defaults(fn=None, add_options=_grid_commands, reads_data=False)


def _grid_commands(grid: argparse.ArgumentParser) -> None:
    """The options and subcommands of ``grid``."""
    from pipeline.grid.env import ENV_VERSION
    from pipeline.grid.folders import GRID_BENCH, GRID_REPORT
    from pipeline.grid.registry import planner_names

    grid.add_argument("--data", default=argparse.SUPPRESS,
                      help="data root; the grid's files go to <data>/grid/env<version>/ "
                      "(default: sitcost's --data, $SITCOST_DATA or data/default)")  # fmt: skip
    gsub = grid.add_subparsers(dest="grid_command", required=True)
    where = f"<data>/grid/env{ENV_VERSION}"

    p = gsub.add_parser("maps", help="list maps with size and density")
    _map_options(p, "all")
    p.set_defaults(fn=cmd_maps)

    p = gsub.add_parser(
        "eval",
        help="run the protocol maps x seeds x K x planners",
        description="Run every missing episode (resumable), then print and save the summary.",
    )
    _map_options(p, "test")
    p.add_argument("--seeds", type=parse_seeds, default=list(range(20)),
                   help="a count N (seeds 0..N-1) or a list/range (default: 20)")  # fmt: skip
    p.add_argument("--k", type=parse_int_list, default=parse_int_list(DEFAULT_KS),
                   help=f"obstacle counts (default: {DEFAULT_KS})")  # fmt: skip
    p.add_argument("--planners", type=parse_names, default=["astar", "sastar"],
                   help="comma list of registered planners (default: astar,sastar)")  # fmt: skip
    p.add_argument("--out", help=f"folder of episode files (default: {where}/episodes)")
    p.add_argument("--report", default=str(GRID_REPORT),
                   help="summary JSON to write, '' for none (default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--priors", help=f"learned priors file (default: {where}/learned/priors.parquet)"
    )
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default: 1)")
    _episode_options(p)
    p.set_defaults(fn=cmd_eval)

    p = gsub.add_parser(
        "learn",
        help="learn per-cell blockage priors from recorded, ingested episodes",
        description="Record learning episodes as MCAP traces (seeds >= 10000, disjoint from the "
        "evaluation seeds), ingest them through the log pipeline, count per (map, K, cell) with "
        "sql/grid_blockage.sql and write the priors the observant-learned planner reads.",
    )
    _map_options(p, "test")
    p.add_argument("--seeds", type=parse_seeds, default=list(range(10_000, 10_003)),
                   help="learning seeds (default: 10000:10002)")  # fmt: skip
    p.add_argument("--k", type=parse_int_list, default=parse_int_list(DEFAULT_KS),
                   help=f"obstacle counts (default: {DEFAULT_KS})")  # fmt: skip
    p.add_argument("--planner", default="observant", help="planner of the learning episodes")
    p.add_argument(
        "--data-root", help=f"data root of the learning traces (default: {where}/learned/data)"
    )
    p.add_argument("--out", help=f"priors file (default: {where}/learned/priors.parquet)")
    p.add_argument("--info", help=f"what was learned from (default: {where}/learned/info.json)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default: 1)")
    p.set_defaults(fn=cmd_learn)

    p = gsub.add_parser(
        "report",
        help="write reports/grid.json: every planner, the study's policy, the three checks",
    )
    for name, what in SECTIONS:
        p.add_argument(f"--{name}", help=f"episodes {what} (default: {where}/eval/{name})")
    p.add_argument("--tuning", help=f"folder of the parameter-search logs (default: {where}/tune)")
    p.add_argument(
        "--learned-info",
        help=f"what the priors were learned from (default: {where}/learned/info.json)",
    )
    p.add_argument("--planners", type=parse_names, default=None, help="planners to report")
    p.add_argument("--headline", default="observant", help="the planner checked against the study")
    p.add_argument("--bench", default=str(GRID_BENCH),
                   help="speed figures of bench/bench_grid.py --json (default: %(default)s)")  # fmt: skip
    p.add_argument("--report", default=str(GRID_REPORT), help="(default: %(default)s)")
    p.set_defaults(fn=cmd_report)

    p = gsub.add_parser("summary", help="print the summary table of existing results")
    p.add_argument("--out", help=f"folder of episode files (default: {where}/episodes)")
    p.set_defaults(fn=cmd_summary)

    p = gsub.add_parser("episode", help="play one episode and print its row as JSON")
    _map_options(p, "test")
    p.add_argument("--map", required=True, help="map name")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--k", type=int, default=100)
    p.add_argument("--planner", default="sastar", choices=planner_names())
    p.add_argument("--trace", metavar="DIR", help="write the episode as an MCAP trace into DIR")
    _episode_options(p)
    p.set_defaults(fn=cmd_episode)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``grid ...`` on its own (``python -m pipeline.grid.cli eval ...``)."""
    parser = argparse.ArgumentParser(prog="sitcost grid", description=__doc__)
    _grid_commands(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.fn(args))
    except SitcostError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
