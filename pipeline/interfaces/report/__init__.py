"""The report stage: self-contained HTML pages with inline SVG figures (``sitcost report``).

``register(sub)`` adds the ``report`` command to the project's CLI.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.core import paths
from pipeline.interfaces.args import when_arg


def cmd_report(args: argparse.Namespace) -> int:
    """Build the report of the dataset at --data into --out."""
    from pipeline.core.paths import DataPaths
    from pipeline.interfaces.report.build import build_report

    out = Path(args.out)
    files = build_report(
        DataPaths(Path(args.data)),
        out,
        situations=args.situations or None,
        recovery=Path(args.recovery) if args.recovery else out / "recovery.json",
        learning=Path(args.learning) if args.learning else out / "learning.json",
        grid=Path(args.grid) if args.grid else out / "grid.json",
        world=args.world,
        key=args.key,
    )
    print(f"wrote {len(files)} pages: {out / 'index.html'}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``report`` command to a subparsers object."""
    p = sub.add_parser(
        "report",
        help="self-contained HTML report -> <out>/index.html",
        description="Write index.html and the pages it links (inline SVG, no "
        "script, no network), from the dataset at --data and the JSON reports.",
    )
    p.add_argument("--out", default=str(paths.REPORTS), help="output folder (default: reports/)")
    p.add_argument(
        "--situations",
        nargs="+",
        type=when_arg,
        metavar="ISO_TIME",
        help="local times drawn side by side (default: by the world's schedule; "
        "exposition: the paper's Wednesday 01:05 and Tuesday 09:45)",
    )
    p.add_argument("--recovery", help="recovery report (default: <out>/recovery.json)")
    p.add_argument("--learning", help="learning report (default: <out>/learning.json)")
    p.add_argument("--grid", help="grid testbed report (default: <out>/grid.json)")
    p.add_argument("--world", help="which world, if the dataset has several")
    p.add_argument(
        "--key",
        help="the dataset's key in recovery.json and learning.json "
        "(default: the data folder's name)",
    )
    p.set_defaults(fn=cmd_report)
