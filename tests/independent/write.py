"""Write a dataset of independent ROS 2 bags on a route graph, with its truth beside it.

    python -m tests.independent.write --graph G.geojson --runs 200 --days 7 --seed S --out DIR
        [--schedule sched.yaml] [--route-topics] [--speed 0.5] [--jobs 2]

DIR/raw/run-NNNN/ are rosbag2 folders (metadata.yaml + MCAP); DIR/indie_truth/run-NNNN.json
the true traversals of each run (never in the bag); DIR/indie_truth/writer.json the settings,
the schedule's rules and the graph; DIR/graph.geojson a copy of the graph. --graph takes a path,
a graph of ../shared/data/nav2 by stem (depot_graph, turtlebot3_graph, sample_graph) or a
hand-made graph by name (graphs.HAND_MADE). Same arguments give the same bytes.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests.independent import amcl, bagio, graphs, messages, robot, schedule
from tests.independent.graphs import Graph

TRUTH_DIR = "indie_truth"


@dataclass(frozen=True)
class Job:
    graph_path: str
    out: str
    seed: int
    runs: int
    days: int
    schedule_path: str | None
    route_topics: bool
    speed_m_s: float
    legs: tuple[int, int] = (2, 4)


def _setup(job: Job) -> tuple[Graph, schedule.Schedule, list[int]]:
    g = graphs.load(job.graph_path)
    sched = schedule.load(Path(job.schedule_path) if job.schedule_path else None, g)
    starts = sched.run_starts(job.runs, job.days, np.random.default_rng([job.seed, 0x5EED]))
    return g, sched, starts


_STATE: dict[str, Any] = {}


def _state(job: Job) -> dict[str, Any]:
    if _STATE.get("job") != job:
        g, sched, starts = _setup(job)
        ts = bagio.typestore()
        _STATE.update(
            job=job,
            graph=g,
            sched=sched,
            starts=starts,
            ts=ts,
            tp=messages.Templates(ts, amcl.Localiser().particles),
        )
    return _STATE


def write_run(job: Job, i: int) -> dict[str, Any]:
    """Write run ``i``: its bag and its truth file; returns the truth."""
    st = _state(job)
    g: Graph = st["graph"]
    rng = np.random.default_rng([job.seed, i])
    bot = robot.Robot(speed_m_s=job.speed_m_s)
    loc = amcl.Localiser()
    legs = int(rng.integers(job.legs[0], job.legs[1] + 1))
    run = robot.drive(g, bot, st["sched"], rng, st["starts"][i], legs)
    s = robot.sample(run, bot.rate_hz)
    od = amcl.odometry(s, loc, rng)
    cl = amcl.clouds(s, amcl.update_indices(od, loc), loc, rng)
    name = f"run-{i:04d}"
    out = Path(job.out)
    folder = out / "raw" / name
    if folder.exists():
        shutil.rmtree(folder)
    bagio.write_bag(
        st["ts"], folder, messages.topics(st["tp"], g, run, s, od, cl, job.route_topics)
    )
    truth = {
        "bag": name,
        "graph": g.name,
        "nominal_speed_m_s": job.speed_m_s,
        "timezone": st["sched"].timezone,
        "start_ns": run.t0[0],
        "end_ns": run.end_ns,
        "updates": int(cl.idx.size),
        "bimodal_updates": int(cl.bimodal.sum()),
        "legs": run.legs,
        "traversals": run.traversals,
    }
    (out / TRUTH_DIR / f"{name}.json").write_text(json.dumps(truth, indent=1) + "\n")
    return truth


def write_dataset(job: Job, jobs: int = 1, progress: bool = True) -> list[dict[str, Any]]:
    out = Path(job.out)
    (out / "raw").mkdir(parents=True, exist_ok=True)
    (out / TRUTH_DIR).mkdir(parents=True, exist_ok=True)
    g, sched, _ = _setup(job)
    shutil.copyfile(job.graph_path, out / "graph.geojson")
    settings = {
        **{k: v for k, v in asdict(job).items() if k != "out"},
        "graph": g.name,
        "robot": asdict(robot.Robot(speed_m_s=job.speed_m_s)),
        "localiser": asdict(amcl.Localiser()),
        "timezone": sched.timezone,
        "start": sched.start.isoformat(),
        "rules": [
            {
                "name": r.name,
                "edges": sorted(r.edges),
                "days": sorted(r.days),
                "from_s": r.start_s,
                "to_s": r.end_s,
                "slowdown": r.slowdown,
            }
            for r in sched.rules
        ],
    }
    (out / TRUTH_DIR / "writer.json").write_text(json.dumps(settings, indent=1) + "\n")
    t0 = time.monotonic()
    truths: list[dict[str, Any]] = []
    if jobs <= 1:
        it: Any = (write_run(job, i) for i in range(job.runs))
    else:
        pool = ProcessPoolExecutor(max_workers=jobs)
        it = pool.map(write_run, [job] * job.runs, range(job.runs), chunksize=4)
    for k, tr in enumerate(it, 1):
        truths.append(tr)
        if progress and (k % 20 == 0 or k == job.runs):
            print(f"  {k}/{job.runs} bags, {time.monotonic() - t0:.0f} s", file=sys.stderr)
    if jobs > 1:
        pool.shutdown()
    return truths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tests.independent.write",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--graph", required=True, help="GeoJSON path, public stem or hand-made name")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--schedule", type=Path, default=None, help="schedule recipe (YAML)")
    ap.add_argument("--route-topics", action="store_true", help="record nav2_route's topics")
    ap.add_argument("--speed", type=float, default=0.5, help="nominal speed, m/s")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    a = ap.parse_args(argv)
    path = graphs.resolve(a.graph, a.out)
    job = Job(
        str(path.resolve()),
        str(a.out),
        a.seed,
        a.runs,
        a.days,
        str(a.schedule) if a.schedule else None,
        a.route_topics,
        a.speed,
    )
    t0 = time.monotonic()
    truths = write_dataset(job, jobs=max(1, min(a.jobs, os.cpu_count() or 1)))
    n = sum(len(t["traversals"]) for t in truths)
    print(f"wrote {len(truths)} bags ({n} traversals) to {a.out} in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
