"""A week of DynamicEdges windows (`sitcost nav2 windows`) on trained data roots: how many windows,
how big the requests, how exact, which routes, and how long it takes.

Run: .venv/bin/python bench/bench_windows.py ROOT[:FROM] ... [--instants 1000] [--seed 0]
(FROM: the week's first local midnight, default the Monday of the first event's week).

Per data root, in one run:
- windows per week; request size (adjusted edges, CDR bytes, JSON bytes);
- at ``--instants`` random instants: nominal + adjustment against the instant's static export,
  edge by edge (largest relative error), the replayed route server's route against our
  planner's priced as the export prices (share identical, share of equal cost), and where our
  planner's own pricing (goal and prior arc known) routes otherwise, how often and what it costs
  (pipeline.interfaces.nav2_routes.check_instants); every request encoded to CDR and back;
- time to compute the week of windows (export_windows: windows, requests, checks), per window,
  and against the baseline measured in the same run: one static export (``lookup.weights`` and
  the route graph of one instant, what `sitcost nav2 --when` computes), i.e. how many static
  exports a week of windows costs.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime, timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import orjson
import polars as pl
from common import best_of, machine

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import dataset_world, scan
from pipeline.interfaces.nav2 import route_graph_geojson
from pipeline.interfaces.nav2_routes import check_instants, routes_by_window
from pipeline.interfaces.nav2_srv import decode_request, encode_request
from pipeline.interfaces.nav2_windows import export_windows, windows_doc
from pipeline.model import clock
from pipeline.model.costs import CostLookup, Situation

SPEED = 35.0


def first_monday(dp: DataPaths, tz: str) -> datetime:
    t = scan(dp, "events").select(pl.col("entry_ns").min()).collect().item()
    day = clock.local_datetime(int(t), tz).date()
    return datetime.combine(day - timedelta(days=day.weekday()), datetime.min.time())


def bench(root: str, start: str | None, instants: int, seed: int) -> None:
    dp = DataPaths(Path(root))
    world = dataset_world(dp)
    lookup = CostLookup.load(dp.costs)
    t0_local = datetime.fromisoformat(start) if start else first_monday(dp, world.timezone)
    t0 = clock.utc_ns(t0_local, world.timezone)
    t1 = clock.utc_ns(t0_local + timedelta(days=7), world.timezone)
    print(
        f"{root}: world {world.name} ({len(world.arcs)} arcs, {world.timezone}), "
        f"{lookup.table.height} leaves, week from {t0_local:%Y-%m-%d %H:%M} local"
    )
    t = time.perf_counter()
    export = export_windows(world, lookup, t0, t1, SPEED)
    week_s = time.perf_counter() - t
    n = len(export.windows)

    def one_static() -> None:
        when = clock.local_datetime((t0 + t1) // 2, world.timezone)
        w = lookup.weights(Situation(when, SPEED), sorted(world.arcs)).weights
        route_graph_geojson(world, w, SPEED)

    static_s = best_of(one_static, 5)
    sizes = [len(encode_request(r, f"window {i}")) for i, r in enumerate(export.requests)]
    for i, r in enumerate(export.requests):  # every request round-trips
        back = decode_request(encode_request(r, f"window {i}"))
        assert [a["edgeid"] for a in back["adjust_edges"]] == [
            a["edgeid"] for a in r["adjust_edges"]
        ]
    doc = orjson.dumps(windows_doc(world, export, SPEED))
    secs = sorted((w.end_ns - w.start_ns) / 1e9 for w in export.windows)
    print(
        f"  windows per week: {n} (shortest {secs[0]:.0f} s, median {secs[len(secs) // 2]:.0f} s, "
        f"longest {secs[-1] / 3600:.1f} h; {sum(s < 60 for s in secs)} shorter than a minute)"
    )
    print(
        f"  request: {len(export.requests[0]['adjust_edges'])} adjusted edges of "
        f"{len(export.nominal)}, {sizes[0]} B CDR (all {min(sizes)}-{max(sizes)} B), "
        f"windows.json {len(doc) / 1e6:.2f} MB; all {n} requests round-trip through CDR"
    )
    print(
        f"  compute a week: {week_s:.2f} s, {week_s / n * 1e3:.1f} ms per window; one static "
        f"export {static_s * 1e3:.1f} ms; week / static export = {week_s / static_s:.0f}"
    )
    t = time.perf_counter()
    got = check_instants(world, lookup, export, SPEED, n=instants, seed=seed)
    check_s = time.perf_counter() - t
    p = got["prior_arc"]
    print(
        f"  {instants} random instants ({check_s:.1f} s): max relative error of nominal + "
        f"adjustment vs export {got['max_rel_error']:.2e}; replay route = our planner's "
        f"{got['same_route']:.4f} (equal cost {got['same_cost']:.4f}, largest gap where "
        f"they differ {got['max_gap_s']:.2e} s)"
    )
    print(
        f"  prior-arc pricing routes otherwise: {p['tasks_routed_otherwise']} of {instants} "
        f"({p['share']:.3f}), {p['mean_s_lost_when_otherwise']:.2f} s lost when it does "
        f"(max {p['max_s_lost']:.2f} s), {p['mean_s_lost_per_task']:.3f} s per task"
    )
    r = routes_by_window(world, export)
    print(f"  routes by window: {r['summary']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("roots", nargs="+", help="trained data roots, ROOT or ROOT:YYYY-MM-DDTHH:MM")
    ap.add_argument("--instants", type=int, default=1000, help="random instants (1000)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(machine())
    for spec in args.roots:
        root, _, start = spec.partition(":")
        bench(root, start or None, args.instants, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
