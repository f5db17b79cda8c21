"""What every command group shares: adding a command, its common options, the data root."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

from pipeline.core import paths
from pipeline.core.store import Store
from pipeline.interfaces.args import finite_positive, positive_int, when_arg

__all__ = [
    "SPEED_CM_S",
    "WHEN_HELP",
    "Options",
    "Run",
    "Subparsers",
    "command",
    "data_paths",
    "data_root",
    "dump",
    "jobs_option",
    "keyed_report_options",
    "load_lookup",
    "merge_into",
    "root_lock",
    "scheduler_option",
    "situation_options",
    "speed_option",
    "task_options",
    "when_option",
    "world_option",
]

if TYPE_CHECKING:
    from pipeline.model.costs import CostLookup

Run = Callable[[argparse.Namespace], int]
Options = Callable[[argparse.ArgumentParser], None]

# The commanded speed a situation assumes when none is given, cm/s.
SPEED_CM_S = 35.0

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def command(
    sub: Subparsers,
    name: str,
    help: str,
    options: Options,
    run: Run | None,
    *,
    reads_data: bool = False,
    description: str | None = None,
) -> argparse.ArgumentParser:
    """Add command ``name``: its parser and help line now, ``options(parser)`` when the command
    is given, ``run(args)`` to run it (None: a group whose subcommands run); ``reads_data``:
    the data root must exist; ``description``: the text its --help opens with."""
    p: argparse.ArgumentParser = sub.add_parser(name, help=help, description=description)
    p.set_defaults(fn=run, add_options=options, reads_data=reads_data)
    return p


def data_paths(args: argparse.Namespace) -> paths.DataPaths:
    """The folders of the dataset at ``--data``."""
    return paths.DataPaths(Path(args.data))


def data_root(args: argparse.Namespace) -> paths.DataPaths | Store:
    """The dataset at ``--data``: a local root's folders, or the Store of an ``s3://`` root
    (UsageError when nothing is under it: a missing bucket or a mistyped prefix)."""
    from pipeline.core.errors import UsageError
    from pipeline.core.store import is_url

    if not is_url(args.data):
        return data_paths(args)
    store = Store(args.data)
    try:
        found = store.fs.ls(store.key(""), detail=False)  # one request: the top level
    except FileNotFoundError:
        found = []
    if not found:
        raise UsageError(f"{store}: no such data root (nothing under it; --data, or $SITCOST_DATA)")
    return store


def load_lookup(root: paths.DataPaths | Store) -> CostLookup:
    """The cost lookup of a data root (models/costs.parquet, on a disk or a bucket)."""
    from pipeline.model.costs import CostLookup

    return CostLookup.load_store(root) if isinstance(root, Store) else CostLookup.load(root.costs)


def root_lock(
    root: paths.DataPaths | Store, what: str, shared: bool = False
) -> AbstractContextManager[None]:
    """The data root's lock for a command: pipeline.core.lock.data_lock on a local root, the
    lease of pipeline.core.lease on an object-store root."""
    if isinstance(root, Store):
        from pipeline.core.lease import store_lock

        return store_lock(root, what, shared=shared)
    from pipeline.core.lock import data_lock

    return data_lock(root.root, what, shared=shared)


def dump(obj: object) -> str:
    """``obj`` as the project's JSON text (pipeline.core.atomic.json_bytes), without the
    final newline that print adds."""
    from pipeline.core.atomic import json_bytes

    return json_bytes(obj).decode().removesuffix("\n")


def merge_into(path: Path, key: str, value: object) -> None:
    """Set ``key`` of the JSON object in ``path`` (created if absent), atomically."""
    import orjson

    from pipeline.core.atomic import write_json

    doc = orjson.loads(path.read_bytes()) if path.exists() else {}
    doc[key] = value
    write_json(path, doc)


def jobs_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--jobs", type=positive_int, default=1, help="worker processes")


def scheduler_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scheduler",
        help="run on a Dask cluster: local, local:N or tcp://host:8786 (default: this machine)",
    )


def keyed_report_options(p: argparse.ArgumentParser, example: str) -> None:
    """--out and --key of a command whose figures go under the dataset's key (merge_into)."""
    p.add_argument("--out", help=f"JSON report to add this dataset's figures to (e.g. {example})")
    p.add_argument("--key", help="the dataset's key in that report (default: the data folder)")


WHEN_HELP = (
    "local time, ISO 8601 (2024-03-06T12:15); with a UTC offset (Z, +05:00) it is converted "
    "to the site's local time"
)


def when_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--when", required=True, type=when_arg, help=WHEN_HELP)


def speed_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--speed",
        type=finite_positive,
        default=SPEED_CM_S,
        help=f"commanded speed, cm/s ({SPEED_CM_S:g})",
    )


def world_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", help="which world, if the dataset has several")


def task_options(p: argparse.ArgumentParser) -> None:
    """--goal and --prior-arc: what a situation knows of the task."""
    p.add_argument("--goal", help="goal node of the task (default: unknown)")
    p.add_argument("--prior-arc", type=int, help="arc just traversed (default: unknown)")


def situation_options(p: argparse.ArgumentParser) -> None:
    """The options of a Situation (pipeline.model.costs): when, speed, goal, prior arc; and
    the world."""
    when_option(p)
    speed_option(p)
    task_options(p)
    world_option(p)
