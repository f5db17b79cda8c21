"""The ``sitcost`` command: the command groups of pipeline.interfaces.commands and the grid's,
each adding its commands; the Makefile only wires them together."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import pipeline
from pipeline.core import paths
from pipeline.core.errors import SitcostError, UsageError
from pipeline.core.store import Store
from pipeline.grid import cli as grid
from pipeline.interfaces.commands import (
    data,
    learn,
    nav2,
    process,
    report,
    root,
    sql,
    study,
    world,
)

__all__ = ["Parser", "build_parser", "main"]

# the groups in the order `sitcost --help` lists their commands
GROUPS = (data, process, learn, nav2, study, world, report, sql, root, grid)

# What `sitcost --help` tells a user (the module docstring is for developers).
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


class Subcommands(argparse._SubParsersAction):  # type: ignore[type-arg]
    """Subparsers that add the chosen command's options (its ``add_options`` default) before
    parsing them: a command's option defaults are read only when that command is given."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        name = values[0] if isinstance(values, list | tuple) and values else None
        chosen = self._name_parser_map.get(name) if isinstance(name, str) else None
        add_options = chosen.get_default("add_options") if chosen is not None else None
        if chosen is not None and add_options is not None:
            chosen.set_defaults(add_options=None)
            add_options(chosen)
        super().__call__(parser, namespace, values, option_string)


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        print(f"sitcost {pipeline.__version__}")
        parser.exit()


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``sitcost costs: argument --when: ...``) and
    subcommands whose options are added when they are given."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.register("action", "parsers", Subcommands)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {' '.join(message.split())} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``sitcost`` parser: every group's commands, each command's options still to come."""
    p = Parser(
        prog="sitcost",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--version", action=_Version, nargs=0, help="show program's version number and exit"
    )
    p.add_argument(
        "--data",
        default=paths.default_data(),
        help="data root of the dataset (default $SITCOST_DATA or data/default)",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.register(sub)
    return p


# the clients' own errors: a missing credential, an endpoint that does not answer, ...
_STORAGE_CLIENTS = ("botocore.", "aiobotocore.", "aiohttp.")
_SECRETS = ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN")


def _storage_fault(exc: BaseException) -> BaseException | None:
    """The object-store client's error that ``exc`` is or was raised from, if any."""
    seen: set[int] = set()
    at: BaseException | None = exc
    while at is not None and id(at) not in seen:
        seen.add(id(at))
        if any(t.__module__.startswith(_STORAGE_CLIENTS) for t in type(at).__mro__):
            return at
        at = at.__cause__ or at.__context__
    return None


def _storage_message(args: argparse.Namespace, fault: BaseException) -> str:
    """One line naming the s3:// root(s) of the command and the client's fault, with no
    credential in it (whatever the client's text quotes)."""
    roots = [
        v
        for v in (getattr(args, k, None) for k in ("data", "src", "dst"))
        if isinstance(v, str) and v.startswith("s3://")
    ]
    text = " ".join(str(fault).split()) or type(fault).__name__
    for name in _SECRETS:
        secret = os.environ.get(name, "")
        if len(secret) >= 4:
            text = text.replace(secret, "***")
    where = ", ".join(dict.fromkeys(roots)) or "object storage"
    return f"sitcost: {where}: {type(fault).__name__}: {text} (endpoint and credentials: AWS_*)"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print("sitcost: interrupted", file=sys.stderr)
        return 130
    fn: Handler = args.fn
    try:
        root = paths.data_location(args.data)
        if isinstance(root, Store):  # args.data stays the URL, the command opens it
            if not getattr(args, "takes_store", False):
                raise UsageError(
                    f"sitcost {args.command}: takes a local data root, not {root} "
                    "(object storage: see docs/object-storage.md)"
                )
            args.data = root.url
        else:
            args.data = str(root)  # a file:// URL read as its path
        if args.reads_data and isinstance(root, Path) and not root.is_dir():
            raise UsageError(f"{args.data}: no such data root (--data, or $SITCOST_DATA)")
        return fn(args)
    except SitcostError as exc:
        print(f"sitcost: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left (`sitcost sql ... | head`): stop quietly, as cat does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's final flush
        return 141  # 128 + SIGPIPE, what a shell reports for a writer the pipe stopped
    except OSError as exc:  # disk full, permission denied, ...: the machine's fault, not input
        where = f": {exc.filename}" if exc.filename else ""
        text = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
        print(f"sitcost: {text}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sitcost: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an object store's client: no credentials, no endpoint, ...
        fault = _storage_fault(exc)
        if fault is None:
            raise
        print(_storage_message(args, fault), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
