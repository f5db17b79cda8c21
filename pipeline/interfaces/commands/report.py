"""The ``report`` command: the self-contained HTML report of a dataset."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.core import paths
from pipeline.interfaces.args import site_time, when_arg
from pipeline.interfaces.commands.base import Subparsers, command, data_root, world_option

__all__ = ["register"]


def _report_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=str(paths.REPORTS), help="output folder (default: reports/)")
    p.add_argument(
        "--situations",
        nargs="+",
        type=when_arg,
        metavar="ISO_TIME",
        help="local times drawn side by side (default: by the world's schedule; "
        "exposition: the paper's Wednesday 01:05 and Tuesday 09:45); a time with a UTC offset "
        "is converted to the site's local time",
    )
    p.add_argument("--recovery", help="recovery report (default: <out>/recovery.json)")
    p.add_argument("--learning", help="learning report (default: <out>/learning.json)")
    p.add_argument("--grid", help="grid testbed report (default: <out>/grid.json)")
    world_option(p)
    p.add_argument(
        "--key",
        help="the dataset's key in recovery.json and learning.json "
        "(default: the data folder's name)",
    )


def _run_report(args: argparse.Namespace) -> int:
    """Build the report of the dataset at --data into --out."""
    from pipeline.interfaces.report.build import build_report

    dp = data_root(args)
    situations = args.situations or None
    if situations and any(t.tzinfo is not None for t in situations):
        from pipeline.formats.catalog import dataset_world

        zone = dataset_world(dp, args.world).timezone
        situations = [site_time(t, zone) for t in situations]
    out = Path(args.out)
    files = build_report(
        dp,
        out,
        situations=situations,
        recovery=Path(args.recovery) if args.recovery else out / "recovery.json",
        learning=Path(args.learning) if args.learning else out / "learning.json",
        grid=Path(args.grid) if args.grid else out / "grid.json",
        world=args.world,
        key=args.key,
    )
    print(f"wrote {len(files)} pages: {out / 'index.html'}", file=sys.stderr)
    return 0


def register(sub: Subparsers) -> None:
    """Add ``report``."""
    command(
        sub,
        "report",
        "self-contained HTML report -> <out>/index.html",
        _report_options,
        _run_report,
        reads_data=True,
        description="Write index.html and the pages it links (inline SVG, no "
        "script, no network), from the dataset at --data and the JSON reports.",
    ).set_defaults(takes_store=True)
