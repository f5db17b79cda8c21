"""Commands that hand the learned costs to ROS 2 tools: ``nav2`` (a Nav2 route-server graph)
and ``scene`` (a Foxglove MCAP of the costs through a day)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core.errors import SitcostError, UsageError
from pipeline.interfaces.args import site_time, when_arg
from pipeline.interfaces.commands.base import (
    WHEN_HELP,
    Subparsers,
    command,
    data_root,
    load_lookup,
    speed_option,
    task_options,
    world_option,
)

__all__ = ["register"]


def _nav2_options(p: argparse.ArgumentParser) -> None:
    # --when and --out are checked in _run_nav2: `nav2 windows` takes a range instead
    p.add_argument("--when", type=when_arg, help=f"{WHEN_HELP} (required)")
    speed_option(p)
    task_options(p)
    world_option(p)
    p.add_argument("--out", help="output .geojson (required)")
    p.add_argument("--frame", default="map", help="frame of the node coordinates (map)")
    p.add_argument(
        "--overridable",
        action="store_true",
        help="let Nav2's edge scorer plugins re-score edges (default: use the file's cost)",
    )
    from pipeline.interfaces.nav2_windows import register as register_windows

    register_windows(p)


def _run_nav2(args: argparse.Namespace) -> int:
    from pipeline.formats.catalog import dataset_world
    from pipeline.interfaces.nav2 import route_graph_geojson, write_route_graph
    from pipeline.model.costs import Situation

    missing = [o for o, v in (("--when", args.when), ("--out", args.out)) if v is None]
    if missing:
        raise UsageError(f"nav2: {' and '.join(missing)} required (or: sitcost nav2 windows)")
    dp = data_root(args)
    world = dataset_world(dp, args.world)
    s = Situation(site_time(args.when, world.timezone), args.speed, args.prior_arc, args.goal)
    weights = load_lookup(dp).weights(s, sorted(world.arcs)).weights
    graph = route_graph_geojson(world, weights, args.speed, args.frame, args.overridable)
    write_route_graph(Path(args.out), graph)
    n_nodes = sum(f["geometry"]["type"] == "Point" for f in graph["features"])
    print(f"wrote {args.out}: {n_nodes} nodes, {len(graph['features']) - n_nodes} directed edges")
    return 0


def _scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--day", required=True, help="local date at the site, YYYY-MM-DD")
    p.add_argument("--every", type=int, default=15, help="minutes between scenes (15)")
    speed_option(p)
    task_options(p)
    world_option(p)
    p.add_argument("--out", required=True, help="output .mcap")


def _run_scene(args: argparse.Namespace) -> int:
    from datetime import date

    from pipeline.formats.catalog import dataset_world
    from pipeline.interfaces.nav2 import scene_mcap, scene_messages

    dp = data_root(args)
    world = dataset_world(dp, args.world)
    try:
        day = date.fromisoformat(args.day)
    except ValueError:
        raise SitcostError(f"--day {args.day!r} is not YYYY-MM-DD") from None
    msgs = scene_messages(
        world, load_lookup(dp), day, args.every, args.speed, args.goal, args.prior_arc
    )
    scene_mcap(Path(args.out), world, msgs)
    print(f"wrote {args.out}: {len(msgs)} scenes of {world.name} on {day} ({world.timezone})")
    return 0


def register(sub: Subparsers) -> None:
    """Add ``nav2`` and ``scene``."""
    command(
        sub,
        "nav2",
        "a situation's costs as a Nav2 route-server GeoJSON graph",
        _nav2_options,
        _run_nav2,
        reads_data=True,
    ).set_defaults(takes_store=True)
    command(
        sub,
        "scene",
        "the route graph's learned costs through a day as a Foxglove MCAP scene",
        _scene_options,
        _run_scene,
        reads_data=True,
    ).set_defaults(takes_store=True)
