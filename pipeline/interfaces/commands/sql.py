"""The ``sql`` command: read-only DuckDB SQL over the dataset's tables, one query or a shell."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.interfaces.args import finite_positive, whole_number
from pipeline.interfaces.commands.base import Subparsers, command, data_root

__all__ = ["register"]


def _sql_options(p: argparse.ArgumentParser) -> None:
    from pipeline.interfaces.sql_shell import MAX_ROWS

    p.add_argument("query", nargs="?", help="SQL to run (default: read statements from stdin)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", metavar="FILE", help="write the whole answer to a CSV file")
    out.add_argument("--parquet", metavar="FILE", help="write the whole answer to a Parquet file")
    p.add_argument(
        "--max-rows",
        type=whole_number(0),
        default=MAX_ROWS,
        help=f"rows printed per answer ({MAX_ROWS})",
    )
    p.add_argument(
        "--timeout",
        type=finite_positive,
        help="stop a statement that runs longer than this, in seconds (default: none; "
        "Ctrl-C stops one at any time)",
    )


def _run_sql(args: argparse.Namespace) -> int:
    """One query (printed, or written with --csv/--parquet), or the shell when none is given."""
    from pipeline.formats.db import pending
    from pipeline.interfaces import sql_shell

    dp = data_root(args)
    fmt, file = ("csv", args.csv) if args.csv else ("parquet", args.parquet)
    out = sql_shell.output_file(Path(file), dp) if file else None
    waiting = pending(dp)
    if waiting:  # the views read the last compacted version, which these changes are not in
        print(
            f"sitcost sql: {waiting} traces changed since the last compaction and are not in "
            "the views yet: run `sitcost compact`",
            file=sys.stderr,
        )
    con = sql_shell.open_readonly(dp)
    try:
        if args.query is None:
            interactive = sys.stdin.isatty()
            if interactive:
                print(sql_shell.HELP, file=sys.stderr)
            lines = sql_shell.tty_lines() if interactive else sys.stdin
            return sql_shell.shell(con, lines, sys.stdout, sys.stderr, args.max_rows, args.timeout)
        if out is not None:
            n = sql_shell.export_sql(con, args.query, out, fmt, args.timeout)
            print(f"wrote {n} rows to {file}", file=sys.stderr)
            return 0
        sql_shell.run_sql(con, args.query, sys.stdout, args.max_rows, args.timeout)
        return 0
    finally:
        con.close()


def register(sub: Subparsers) -> None:
    """Add ``sql``."""
    command(
        sub,
        "sql",
        "read-only DuckDB SQL over the dataset's tables (a shell without QUERY)",
        _sql_options,
        _run_sql,
        reads_data=True,
        description="Run read-only SQL over views of every Parquet folder of the dataset at "
        "--data, a folder or s3://bucket/prefix (traces, steps, beliefs, truth, viterbi, events, "
        "recoveries, rejects, costs) and a table of the worlds' arcs (arcs). "
        "Without QUERY: an interactive shell reading statements from stdin. Statements that "
        "would write, or read outside the data folders, are refused; so is --csv or --parquet "
        "FILE inside the data root.",
    ).set_defaults(takes_store=True)
