"""Recovery on bags this project did not write: ours against a map-matching peer, per dataset.

Datasets: the independent writer (tests/independent) on the depot graph and on the hand-made
warehouse (parallel aisles 2 m apart, skip edges), ``--bags`` bags each (200), and on the
turtlebot3 sandbox (edges of about 1 m); the simulator's own depot bags (`sitcost simulate`
of datasets/recipes/depot.yaml cut to ``--sim-bags`` runs) for comparison; optionally a graph
file of your own (``--graph NAME=PATH``, e.g. nav2_route's aws_graph.geojson fetched to /tmp).
Each is imported (`sitcost world import`, America/New_York), processed (`sitcost process`) and
scored with tests/independent/score.py; the baseline (tests/independent/mapmatch.py: HMM map
matching of /amcl_pose) is tuned on ``--train-bags`` bags of another seed and scored on the
same bags by the same rule. Where the import refuses the graph (main: skip edges), the line says
so and the dataset is measured on the graph less its skip edges, each mapped onto the arcs it
passes over (as issue 24 measured it).

    python bench/bench_recovery.py [--bags 200] [--only depot,warehouse] [--work DIR]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import polars as pl
import yaml

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(
    0, str(Path(__file__).parents[1])
)  # tests.independent: the writer, scorer, baseline
from common import machine

from pipeline.core.paths import REPO, DataPaths
from pipeline.studies.evaluate import evaluate_recovery, true_events
from tests.independent import graphs, mapmatch
from tests.independent.score import Event, load_recovered, load_truth, score
from tests.independent.write import TRUTH_DIR, Job, write_dataset

TZ = "America/New_York"
SITCOST = [str(Path(sys.executable).with_name("sitcost"))]
WRITER_SETS = {  # name -> (graph, seed)
    "depot": ("depot_graph", 24),
    "warehouse": ("warehouse", 25),
    "turtlebot3": ("turtlebot3_graph", 26),
}


def run(cmd: list[str], log: Path) -> tuple[bool, str]:
    """Run a command, its output appended to ``log``; (ok, its last stderr line)."""
    p = subprocess.run(cmd, capture_output=True, text=True)
    with log.open("a") as f:
        f.write(f"$ {' '.join(cmd)}\n{p.stdout}{p.stderr}\n")
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    return p.returncode == 0, (lines[-1] if lines else "")


def skip_edges(g: graphs.Graph) -> dict[int, list[int]]:
    """Edges that pass straight through another node -> the edges along them (start to end)."""
    out: dict[int, list[int]] = {}
    pairs = {(e.start, e.end): e.id for e in sorted(g.edges.values(), key=lambda e: -e.id)}
    for e in g.edges.values():
        (ax, ay), (bx, by) = g.nodes[e.start], g.nodes[e.end]
        on = []
        for n, (x, y) in g.nodes.items():
            u = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / e.length_m**2
            off = abs((x - ax) * (by - ay) - (y - ay) * (bx - ax)) / e.length_m
            if n not in (e.start, e.end) and 0 < u < 1 and off < 0.05:
                on.append((u, n))
        if on:
            chain = [e.start] + [n for _, n in sorted(on)] + [e.end]
            sub = [pairs.get((a, b)) for a, b in itertools.pairwise(chain)]
            if all(s is not None for s in sub):
                out[e.id] = [s for s in sub if s is not None]
    return out


def import_world(folder: Path, name: str, log: Path) -> tuple[Path, dict[int, list[int]], str]:
    """The world of a dataset's graph.geojson; where the importer refuses it, the world of the
    graph less its skip edges and self-loops (which the writer never drives). Returns (world,
    skip edge -> its sub-edges, note)."""
    world = folder / "world.yaml"
    cmd = [*SITCOST, "world", "import", "--timezone", TZ, "--name", name, "--out", str(world)]
    ok, err = run([*cmd, str(folder / "graph.geojson")], log)
    if ok:
        return world, {}, ""
    g = graphs.load(folder / "graph.geojson")
    skips = skip_edges(g)
    fc = json.loads((folder / "graph.geojson").read_text())
    feats = fc["features"]
    loops = {
        f["properties"]["id"]
        for f in feats
        if f["geometry"]["type"] != "Point"
        and f["properties"]["startid"] == f["properties"]["endid"]
    }
    fc["features"] = [
        f
        for f in feats
        if f["geometry"]["type"] == "Point" or f["properties"].get("id") not in skips.keys() | loops
    ]
    stripped = graphs.write(fc, folder / "graph-stripped.geojson")
    ok2, err2 = run([*cmd, str(stripped)], log)
    if not ok2:
        raise SystemExit(f"{folder}: import fails even without skip edges and self-loops: {err2}")
    return (
        world,
        skips,
        (
            f"import refused: {err.removeprefix('sitcost: ')}; measured without its "
            f"{len(skips)} skip edges and {len(loops)} self-loops"
        ),
    )


def process(folder: Path, world: Path, jobs: int, log: Path) -> float:
    (folder / "rosbag.yaml").write_text(f"world: {world}\n")
    t0 = time.monotonic()
    ok, err = run([*SITCOST, "--data", str(folder), "process", "--jobs", str(jobs)], log)
    if not ok:
        raise SystemExit(f"{folder}: sitcost process failed: {err}")
    return time.monotonic() - t0


def ours(folder: Path, skips: dict[int, list[int]], names: set[str] | None) -> dict[str, Any]:
    events, edge_arcs, _ = load_recovered(folder)
    for e, sub in skips.items():  # a removed skip edge: the arcs of the edges it passes over
        edge_arcs[e] = [a for s in sub for a in edge_arcs.get(s, [])]
    truth = load_truth(folder)
    if names is not None:
        truth = [t for t in truth if t.trace in names]
        events = [e for e in events if e.trace in names]
    return score(truth, events, edge_arcs)


def _match_bag(args: tuple[Path, Path, mapmatch.Params]) -> list[Event]:
    graph, bag, params = args
    mm = mapmatch.Matcher(graphs.load(graph), params)
    t, x, y, speed = mapmatch.poses(bag)
    return mm.traversals(bag.name, t, x, y, speed)


def baseline(
    folder: Path, train: Path, train_bags: int, bags: list[Path], jobs: int
) -> tuple[dict[str, Any], mapmatch.Params, float]:
    t0 = time.monotonic()
    params, _ = mapmatch.tune(train, train_bags, jobs)
    tuned = time.monotonic() - t0
    graph = folder / "graph.geojson"
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        per = pool.map(_match_bag, [(graph, b, params) for b in bags])
        events = [e for evs in per for e in evs]
    key = mapmatch.Matcher(graphs.load(graph), params).key
    names = {b.name for b in bags}
    truth = [t for t in load_truth(folder) if t.trace in names]
    return score(truth, events, {e: [k] for e, k in key.items()}), params, tuned


def writer_set(name: str, spec: str, seed: int, a: argparse.Namespace, log: Path) -> dict[str, Any]:
    folder = a.work / name
    graph = graphs.resolve(spec, a.work / "graphs")
    for out, runs, s in (
        (folder, a.bags, seed),
        (a.work / f"{name}-train", a.train_bags, seed + 1000),
    ):
        if (
            not (out / TRUTH_DIR / "writer.json").exists()
            or len(list((out / "raw").iterdir())) != runs
        ):
            write_dataset(
                Job(str(graph), str(out), s, runs, a.days, None, False, 0.5),
                jobs=a.jobs,
                progress=False,
            )
    return measure(folder, a.work / f"{name}-train", name, a, log)


def measure(
    folder: Path,
    train: Path,
    name: str,
    a: argparse.Namespace,
    log: Path,
    world: Path | None = None,
) -> dict[str, Any]:
    skips: dict[int, list[int]] = {}
    note = ""
    if world is None:
        world, skips, note = import_world(folder, name, log)
    process_s = process(folder, world, a.jobs, log)
    bags = sorted(p for p in (folder / "raw").iterdir())[: a.baseline_bags]
    names = {b.name for b in bags}
    row = {
        "dataset": name,
        "bags": len(list((folder / "raw").iterdir())),
        "note": note,
        "process_s": process_s,
        "ours": ours(folder, skips, None),
    }
    row["ours_same_bags"] = ours(folder, skips, names)
    row["baseline"], params, row["tune_s"] = baseline(folder, train, a.train_bags, bags, a.jobs)
    row["baseline_params"] = params.__dict__
    row["baseline_bags"] = len(bags)
    return row


def sim_set(a: argparse.Namespace, log: Path) -> dict[str, Any]:
    """The simulator's depot bags; truth from its truth channel, in the writer's format."""
    folder = a.work / "sim-depot"
    recipe = yaml.safe_load((REPO / "datasets" / "recipes" / "depot.yaml").read_text())
    recipe.update(name="depot-bench", n_traces=a.sim_bags)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "recipe.yaml").write_text(yaml.safe_dump(recipe))
    run(
        [
            *SITCOST,
            "--data",
            str(folder),
            "simulate",
            "--recipe",
            str(folder / "recipe.yaml"),
            "--jobs",
            str(a.jobs),
        ],
        log,
    )
    world = REPO / "datasets" / "worlds" / "depot.yaml"
    process_s = process(folder, world, a.jobs, log)
    official = evaluate_recovery(dp := DataPaths(folder))["viterbi"]
    # the truth channel's traversals as the writer's truth files; the graph for the baseline
    spec = yaml.safe_load(world.read_text())
    fwd = {int(arc["id"]): int(arc["forward"][0]) for arc in spec["arcs"]}
    xy = {str(n["id"]): (n["x"], n["y"]) for n in spec["nodes"]}
    ln = {
        int(arc["id"]): math.dist(xy[str(arc["from"])], xy[str(arc["to"])]) for arc in spec["arcs"]
    }
    (folder / TRUTH_DIR).mkdir(exist_ok=True)
    for bag in sorted((folder / "raw").iterdir()):
        te = true_events(dp, bag.name).filter(pl.col("kind") == "traversal")
        trs = [
            {
                "edge": fwd[r["arc"]],
                "entry_ns": r["entry_ns"],
                "exit_ns": r["exit_ns"],
                "weight": r["weight"],
                "length_m": ln[r["arc"]],
            }
            for r in te.iter_rows(named=True)
        ]
        (folder / TRUTH_DIR / f"{bag.name}.json").write_text(
            json.dumps({"bag": bag.name, "traversals": trs})
        )
    (folder / "graph.geojson").write_bytes(graphs.public("depot_graph").read_bytes())
    bags = sorted((folder / "raw").iterdir())[: a.baseline_bags]
    train = a.work / "depot-train"
    if not (train / TRUTH_DIR / "writer.json").exists():
        write_dataset(
            Job(
                str(graphs.public("depot_graph")),
                str(train),
                1024,
                a.train_bags,
                a.days,
                None,
                False,
                0.5,
            ),
            progress=False,
        )
    row: dict[str, Any] = {
        "dataset": "sim-depot",
        "bags": len(list((folder / "raw").iterdir())),
        "process_s": process_s,
        "note": "simulator's bags; sitcost eval: F1 {f1:.3f}, median weight error {median_weight_error:.3f}".format(
            **official
        ),
    }
    row["ours"] = row["ours_same_bags"] = ours(folder, {}, None)
    row["baseline"], params, row["tune_s"] = baseline(folder, train, a.train_bags, bags, a.jobs)
    row["baseline_params"] = params.__dict__
    row["baseline_bags"] = len(bags)
    return row


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'dataset':<12} {'bags':>4} {'true':>5} | {'ours F1':>7} {'P':>5} {'R':>5} {'w med':>6} "
        f"{'w p90':>6} {'ovl s':>6} {'fast':>5} | {'mm F1':>6} {'w med':>6} {'w p90':>6} "
        f"{'fast':>5} {'bags':>4}"
    )
    out = [head, "-" * len(head)]
    for r in rows:
        o, b = r["ours"], r["baseline"]
        out.append(
            f"{r['dataset']:<12} {r['bags']:>4} {o['true_traversals']:>5} | {o['f1']:>7.3f} "
            f"{o['precision']:>5.3f} {o['recall']:>5.3f} {o['weight_error_median']:>6.3f} "
            f"{o['weight_error_p90']:>6.3f} {o['overlap_s_per_trace']:>6.2f} {o['too_fast_events']:>5} | "
            f"{b['f1']:>6.3f} {b['weight_error_median']:>6.3f} {b['weight_error_p90']:>6.3f} "
            f"{b['too_fast_events']:>5} {r['baseline_bags']:>4}"
        )
        if r["baseline_bags"] != r["bags"]:
            s = r["ours_same_bags"]
            out.append(
                f"{'':<12} ours on the baseline's {r['baseline_bags']} bags: F1 {s['f1']:.3f}, "
                f"weight error median {s['weight_error_median']:.3f}"
            )
        if r["note"]:
            out.append(f"{'':<12} {r['note']}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bags", type=int, default=200, help="bags per writer dataset")
    ap.add_argument(
        "--baseline-bags", type=int, default=None, help="score the baseline on the first N"
    )
    ap.add_argument(
        "--train-bags", type=int, default=5, help="bags (another seed) to tune the baseline"
    )
    ap.add_argument("--sim-bags", type=int, default=24, help="simulator depot bags")
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--only", default="depot,warehouse,turtlebot3,sim-depot")
    ap.add_argument("--graph", action="append", default=[], help="NAME=PATH: a graph of your own")
    ap.add_argument("--work", type=Path, default=REPO / "data" / "bench-recovery")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--json", type=Path, default=None, help="write the rows here")
    a = ap.parse_args(argv)
    a.work.mkdir(parents=True, exist_ok=True)
    log = a.work / "bench.log"
    print(machine(), flush=True)
    only = a.only.split(",")
    sets = {k: v for k, v in WRITER_SETS.items() if k in only}
    for spec in a.graph:
        name, _, path = spec.partition("=")
        sets[name] = (str(Path(path).resolve()), 27 + len(sets))
    rows = []
    t0 = time.monotonic()
    for name, (spec, seed) in sets.items():
        rows.append(writer_set(name, spec, seed, a, log))
        print(table(rows[-1:]), f"\n({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    if "sim-depot" in only:
        rows.append(sim_set(a, log))
    print(table(rows))
    print(
        "ours: sitcost process (main's recovery); mm: leuvenmapmatching HMM on /amcl_pose, tuned "
        "on other bags; ovl s: overlapping event time per trace; fast: events with weight < 0.5"
    )
    print(machine())
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
