"""Peak memory of ingesting one big bag, against the bytes it decodes, in the same run.

Each bag (constant clouds of 40,000 particles, 2.56 MB each: a few KB compressed) is ingested
in a fresh process; the figure is its peak RSS growth over the same process importing ingest
and stopping there (the baseline), divided by the message bytes decoded. It bounds what the
cap ``max_bag_bytes`` (rosbag.yaml) lets one bag take. Target: growth / decoded <= 4.
Run: ``python bench/bench_bag_memory.py [--clouds 20 50]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import machine

from pipeline.core.paths import REPO

_RUN = """
import resource, sys
from pathlib import Path
from pipeline.core.paths import DataPaths
from pipeline.stages.ingest import ingest_trace
if len(sys.argv) > 1:
    m = ingest_trace(Path(sys.argv[1]), DataPaths(Path(sys.argv[2])))
    assert m.status == "ok", m.reason
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""
_ENV = {"POLARS_MAX_THREADS": "1", "MALLOC_ARENA_MAX": "2", "PATH": "/usr/bin:/bin"}


def peak(*args: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", _RUN, *args], capture_output=True, text=True, cwd=REPO, env=_ENV
    )
    if out.returncode:
        raise SystemExit(out.stderr[-2000:])
    return int(out.stdout.split()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--clouds", type=int, nargs="+", default=[20, 50], help="bag sizes (20 50)")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from tests.hostile_bags import big_clouds

    print(machine())
    base = peak()
    print(f"baseline (imports only): peak RSS {base / 2**20:.0f} MiB")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "rosbag.yaml").write_text(f"max_bag_bytes: {1 << 40}\n")
        for n in args.clouds:
            bag = big_clouds(n, 40_000)(root / "raw" / f"c{n}")
            decoded = n * 40_000 * 64
            grow = peak(str(bag), str(root)) - base
            print(
                f"{n} clouds x 40000 particles: {decoded / 2**20:.0f} MiB decoded, peak RSS "
                f"+{grow / 2**20:.0f} MiB, growth / decoded = {grow / decoded:.2f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
