"""``sitcost process`` on an object-store data root (issue 27): the test S3 server's bucket.

Starts the test S3 server (tests/s3server.py: moto's server mode on 127.0.0.1), uploads a
processed dataset's raw traces (one PUT each), then times whole ``sitcost --data s3://...``
processes: the first process (every trace's stages on local workers, its objects PUT back), a
no-op process (one listing of the root, the processed index object), one new trace (its stages,
the index, its leaf recompacted on the bucket) and removing it again; beside them the no-op
process of the local source root, in the same run. Wall and CPU seconds (the sitcost process
and its children; the server's own CPU is not in them), the load average on each line. Run:
``python bench/bench_fleet_s3.py [--source data/default] [--jobs 2]`` after ``make data
process``. The bucket's SQL figures and the 10,000-trace root wait for ``sitcost sql`` on s3://.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import load, machine, timed_run

from pipeline.core.paths import REPO
from pipeline.core.store import Store

sys.path.insert(0, str(REPO))
from tests.s3server import environ_with, make_bucket, s3_server

SITCOST = str(Path(sys.executable).parent / "sitcost")


def timed(env: dict[str, str], *args: str) -> tuple[float, float, str]:
    """(wall s, CPU s, last stderr line) of one whole sitcost process."""
    wall, cpu, p = timed_run([SITCOST, *args], env=env, text=True)
    return wall, cpu, (p.stderr.strip().splitlines() or [""])[-1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=str(REPO / "data" / "default"))
    ap.add_argument("--jobs", type=int, default=2, help="worker processes of the first process")
    args = ap.parse_args()
    raw = sorted((Path(args.source) / "raw").glob("*.mcap"))
    if not raw:
        print(f"{args.source}: no raw/*.mcap; run `make data process` first")
        return 1
    print(machine())
    with s3_server() as server:
        make_bucket(server, "fleet")
        env = environ_with(server)
        os.environ.update(server)  # this process's Store uses the server too
        store, url = Store("s3://fleet/root"), "s3://fleet/root"
        t0 = time.perf_counter()
        store.fs.put([str(f) for f in raw], [store.key(f"raw/{f.name}") for f in raw])
        print(f"  uploaded {len(raw)} raw traces in {time.perf_counter() - t0:.1f} s")

        def show(what: str, *extra: str) -> None:
            wall, cpu, last = timed(env, "--data", url, "process", *extra)
            print(f"  {what}: {wall:.1f} s wall / {cpu:.1f} s CPU ({last}) [{load()}]")

        show(f"first process on the bucket (--jobs {args.jobs})", "--jobs", str(args.jobs))
        timed(env, "--data", args.source, "process")  # up to date first (new code reruns)
        wall, cpu, _ = timed(env, "--data", args.source, "process")
        print(f"  no-op process, local source root: {wall:.1f} s wall / {cpu:.1f} s CPU [{load()}]")
        show("no-op process on the bucket")
        store.put(raw[0], "raw/bench-new.mcap")
        show("one new trace on the bucket")
        store.delete("raw/bench-new.mcap")
        show("removed again")
    return 0


if __name__ == "__main__":
    sys.exit(main())
