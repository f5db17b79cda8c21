"""Commands that turn traces into tables: ``process`` (whatever is not up to date),
``ingest`` / ``viterbi`` / ``traversals`` (one stage on named inputs) and ``compact``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.core.errors import UsageError
from pipeline.core.paths import data_location
from pipeline.core.store import Store
from pipeline.interfaces.args import probability_arg
from pipeline.interfaces.commands.base import (
    Subparsers,
    command,
    data_paths,
    dump,
    jobs_option,
    scheduler_option,
)

__all__ = ["register"]

# stage -> what it is given on the command line
STAGES = {"ingest": "MCAP files", "viterbi": "trace ids", "traversals": "trace ids"}


def _stage_options(p: argparse.ArgumentParser) -> None:
    """--threshold and --blame, defaults from the per-trace stages' Settings."""
    from pipeline.stages.traversals import Blame
    from pipeline.wiring.shells import Settings

    default = Settings()
    p.add_argument(
        "--threshold",
        type=probability_arg,
        default=default.threshold,
        help=f"Viterbi end steps: most likely state above this probability ({default.threshold:g})",
    )
    p.add_argument(
        "--blame",
        choices=[b.value for b in Blame],
        default=default.blame.value,
        help=f"who pays for a detour after a missed turn ({default.blame.value})",
    )


def _settings(args: argparse.Namespace) -> object:
    from pipeline.stages.traversals import Blame
    from pipeline.wiring.shells import Settings

    return Settings(threshold=args.threshold, blame=Blame(args.blame))


def _raw_files(args: argparse.Namespace) -> list[Path] | list[str]:
    dp = data_paths(args)
    if args.files:
        files = [Path(f) for f in args.files]
        missing = [f for f in files if not f.exists()]
        if missing:
            raise UsageError(f"{missing[0]}: no such file")
        return files
    if not dp.root.is_dir():
        raise UsageError(f"{dp.root}: no such data root (give FILES, or --data)")
    from pipeline.wiring.run import raw_files

    return raw_files(dp.raw)


def _store(args: argparse.Namespace) -> Store | None:
    """The object-store root --data names, or None for a local one."""
    where = data_location(args.data)
    return where if isinstance(where, Store) else None


def _process_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="*", help="MCAP files (default: every <data>/raw/*.mcap)")
    jobs_option(p)
    scheduler_option(p)
    _stage_options(p)


def _run_process(args: argparse.Namespace) -> int:
    from pipeline.wiring.run import process_traces
    from pipeline.wiring.shells import Settings

    settings = _settings(args)
    assert isinstance(settings, Settings)
    store = _store(args)
    if store is not None:
        if args.files:
            raise UsageError(
                f"sitcost process: {store} is processed whole (every object under raw/); "
                "give no FILES"
            )
        if args.scheduler:
            from pipeline.wiring.cluster import process_store_on_cluster

            ran = process_store_on_cluster(store, settings, args.scheduler)
        else:
            from pipeline.wiring.bucket import process_store

            ran = process_store(store, settings, jobs=args.jobs)
    elif args.scheduler:
        from pipeline.wiring.cluster import process_traces_on_cluster

        files = [Path(f) for f in _raw_files(args)]
        ran = process_traces_on_cluster(data_paths(args), files, settings, args.scheduler)
    else:
        ran = process_traces(data_paths(args), _raw_files(args), settings, jobs=args.jobs)
    rejected = sum(m.status == "rejected" for m in ran)
    print(f"{len(ran)} stage runs, {rejected} rejected (see the rejects table)", file=sys.stderr)
    return 0


def _one_stage_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("items", nargs="+", help=STAGES[p.get_default("stage")])
    _stage_options(p)


def _run_stage(args: argparse.Namespace) -> int:
    """ingest / viterbi / traversals for named traces, regardless of freshness."""
    from pipeline.stages.ingest import ingest_trace, trace_id
    from pipeline.wiring.run import compact_tables
    from pipeline.wiring.shells import Settings, traversals_stage, viterbi_stage

    dp = data_paths(args)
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


def _compact_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--full", action="store_true", help="rebuild it from every staging partition")
    jobs_option(p)


def _run_compact(args: argparse.Namespace) -> int:
    from pipeline.formats.compact import compact
    from pipeline.wiring.run import local_mapper

    store = _store(args)
    if store is not None:
        from pipeline.core.lease import store_lock
        from pipeline.wiring.bucket import compact_bucket

        with store_lock(store, "sitcost compact"):
            res = compact_bucket(store, args.jobs, progress=False, full=args.full)
    else:
        res = compact(data_paths(args), full=args.full, mapper=local_mapper(args.jobs))
    print(dump({"version": res.version, "changed": res.changed, "leaves": res.leaves_written}))
    return 0


def register(sub: Subparsers) -> None:
    """Add ``process``, ``ingest``, ``viterbi``, ``traversals`` and ``compact``."""
    command(
        sub,
        "process",
        "bring ingest, viterbi and traversals up to date",
        _process_options,
        _run_process,
    ).set_defaults(takes_store=True)
    for stage, what in STAGES.items():
        p = command(
            sub,
            stage,
            f"run the {stage} stage on {what}, even if up to date",
            _one_stage_options,
            _run_stage,
            reads_data=stage != "ingest",
        )
        p.set_defaults(stage=stage)
    command(
        sub,
        "compact",
        "fold staging changes into the compacted layer",
        _compact_options,
        _run_compact,
    ).set_defaults(takes_store=True)
