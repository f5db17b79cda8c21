"""The ``world`` commands: a world spec from a site's files (``world import``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.core.errors import UsageError
from pipeline.interfaces.args import safe_name
from pipeline.interfaces.commands.base import Subparsers, command

__all__ = ["register"]


def _import_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("graph", help="nav2_route GeoJSON route graph")
    p.add_argument("--map", help="map-server map YAML (its PGM beside it)")
    p.add_argument("--timezone", help="the site's IANA time zone, e.g. Europe/Madrid (UTC)")
    p.add_argument(
        "--name",
        type=safe_name,
        help="world name (default: the graph file's stem without _graph)",
    )
    p.add_argument(
        "--extra", help="YAML adding description, corridors, schedule, tasks, robot, noise"
    )
    p.add_argument("--out", required=True, help="world spec to write, datasets/worlds/<site>.yaml")


def _run_import(args: argparse.Namespace) -> int:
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
    w = got.world
    try:  # the name a graph file's stem gives, checked as --name is
        safe_name(w.name)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{args.graph}: world name {exc}; give --name") from None
    for warning in got.warnings:
        print(f"sitcost: warning: {warning}", file=sys.stderr)
    model = compile_world(w)
    write_atomic(Path(args.out), got.text.encode())
    oneway = sum(a.oneway for a in w.arcs.values())
    print(
        f"wrote {args.out}: world {w.name}, {len(w.nodes)} nodes, {len(w.arcs)} arcs "
        f"({oneway} one-way), {model.n_cells} cells, {model.n_states} states",
        file=sys.stderr,
    )
    return 0


def _world_options(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="world_command", required=True)
    command(
        sub,
        "import",
        "a world spec from a nav2_route GeoJSON graph (and map-server map)",
        _import_options,
        _run_import,
    )


def register(sub: Subparsers) -> None:
    """Add ``world`` and its subcommand ``import``."""
    command(sub, "world", "world specs from a site's files", _world_options, None)
