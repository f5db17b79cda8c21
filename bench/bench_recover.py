"""Recovery time of ROS 2 bags on their own arc model, against the paper's recovery of the same
ingested bags, in the same run.

Baseline: the paper's Viterbi paths over 1 m cells from the binned beliefs, and their traversal
events (stages/viterbi.py + stages/traversals.py: what a bag cost before it had a model of its
own). Ours: the arc recovery from the cloud (stages/recover: one Viterbi path, node
crossings, events and health); the time to read the bag again for it (the traversals stage
does) is printed beside it. Bags: ``--bags`` of the independent writer's on the
depot graph (tests/independent), ingested once before timing. Run:
``python bench/bench_recover.py``. Target: ours / baseline <= 1 (no slower than what it
replaces).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).parents[1]))  # tests.independent: the bag writer
from common import best_of, machine

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import trace_model
from pipeline.formats.rosbag import BagContents, load_config, read_bag
from pipeline.model.site import import_site
from pipeline.stages.ingest.bag import ingest_bag
from pipeline.stages.recover.events import recover_bag
from pipeline.stages.recover.stage import arc_model_of
from pipeline.stages.traversals import CellRoutes, runs_events
from pipeline.stages.viterbi import runs_to_all_states, viterbi_paths
from pipeline.wiring.run import raw_files
from tests.independent import graphs
from tests.independent.write import Job, write_dataset


def paper(dp: DataPaths, traces: list[str]) -> int:
    n = 0
    for t in traces:
        model = trace_model(dp, t)
        steps = tables.read_partition("steps", dp.steps, t)
        beliefs = tables.read_partition("beliefs", dp.beliefs, t)
        runs = viterbi_paths(model, steps, beliefs, 0.6, evidence="belief")
        ev = runs_events(model, CellRoutes(model), runs, runs_to_all_states(runs), steps)
        n += ev.height
    return n


def read(dp: DataPaths, bags: list[Path]) -> list[BagContents]:
    cfg = load_config(dp.root)
    return [read_bag(b, cfg) for b in bags]


def ours(dp: DataPaths, bags: list[Path], contents: list[BagContents]) -> int:
    n = 0
    for b, c in zip(bags, contents, strict=True):
        world = trace_model(dp, b.name).world
        steps = tables.read_partition("steps", dp.steps, b.name)
        ev, _ = recover_bag(c, steps, world, world.timezone, arc_model_of(world))
        n += ev.height
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bags", type=int, default=8, help="how many bags (8)")
    ap.add_argument("--repeat", type=int, default=3, help="timings per variant, best kept (3)")
    args = ap.parse_args()
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        graph = graphs.public("depot_graph")
        write_dataset(Job(str(graph), str(out / "w"), 1, args.bags, 7, None, False, 0.5), 1, False)
        world = out / "depot.yaml"
        world.write_text(import_site(graph, name="depot", timezone="America/New_York").text)
        dp = DataPaths(out / "data")
        dp.root.mkdir()
        (dp.root / "rosbag.yaml").write_text(f"world: {world}\n")
        bags = [Path(b) for b in raw_files(out / "w" / "raw")]
        for b in bags:
            assert ingest_bag(b, dp).status == "ok"
        traces = [b.name for b in bags]
        contents = read(dp, bags)
        ours(dp, bags[:1], contents[:1])  # the numba kernels compiled (or loaded) first
        base = best_of(lambda: paper(dp, traces), args.repeat)
        mine = best_of(lambda: ours(dp, bags, contents), args.repeat)
        again = best_of(lambda: read(dp, bags), args.repeat)
    print(f"bags: {len(bags)} independent depot bags")
    print(f"paper's cells (viterbi + traversals): {base:.3f} s, {base / len(bags):.3f} s per bag")
    print(
        f"arc recovery (decode + events + health): {mine:.3f} s, {mine / len(bags):.3f} s per "
        f"bag, ratio {mine / base:.2f} (target <= 1)"
    )
    print(
        f"reading the bag again for it (read_bag): {again:.3f} s, {again / len(bags):.3f} s per bag"
    )
    return 0 if mine <= base else 1


if __name__ == "__main__":
    raise SystemExit(main())
