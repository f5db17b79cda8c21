"""The read commands on a bucket against the same data root on the disk (issue 27).

Builds an N-trace data root from a processed and trained source (bench_fleet.build: hard links
of its partitions and raw files), compacts it, copies its lookup, starts moto's S3 server on
127.0.0.1 (tests/s3server.py), copies the root to a bucket with ``sitcost root copy`` and times,
as whole ``sitcost`` processes in the same run: the events group-by and a one-trace filter
(``sql``, best of 3), ``train`` and ``report`` (once each), local root then bucket; it checks
that the bucket's answers, models and pages are the local ones. Wall and CPU seconds (the CPU of
the sitcost process; the S3 server's own work is not in it). Run:
``python bench/bench_store_query.py --traces 1000 [--source data/default]`` after ``make data
process train``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1]))  # tests.s3server: the test S3 server
from bench_fleet import build
from common import machine, timed_run

from pipeline.core.paths import REPO, DataPaths
from pipeline.formats import compact
from tests.s3server import make_bucket, s3_server

SITCOST = str(Path(sys.executable).parent / "sitcost")
QUERIES = {
    "events group-by": "select arc, count(*) as n, avg(weight) as w from events group by arc "
    "order by arc",
    "one-trace filter": "select count(*), avg(commanded_speed_cm_s) from steps "
    "where trace = 'syn-000001'",
}


def run(env: dict[str, str], *args: str) -> tuple[float, float, bytes]:
    """(wall s, CPU s, stdout) of one sitcost process."""
    wall, cpu, got = timed_run([SITCOST, *args], env=env, cwd=REPO)
    return wall, cpu, got.stdout


def best(env: dict[str, str], *args: str) -> tuple[float, float, bytes]:
    runs = [run(env, *args) for _ in range(3)]
    return min(r[0] for r in runs), min(r[1] for r in runs), runs[0][2]


def files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*.*")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--traces", type=int, default=200)
    ap.add_argument("--source", default=str(REPO / "data" / "default"))
    a = ap.parse_args()
    source = DataPaths(Path(a.source))
    print(machine())
    with tempfile.TemporaryDirectory(prefix="bench-store-query-") as tmp, s3_server() as s3:
        env = {**os.environ, **s3}
        local = build(source, Path(tmp) / "root", a.traces)
        compact.compact(local)
        shutil.copytree(source.models, local.models)
        make_bucket(s3, "bench")
        url = "s3://bench/root"
        wall, cpu, _ = run(env, "root", "copy", str(local.root), url)
        n = sum(1 for p in local.root.rglob("*") if p.is_file())
        print(
            f"{a.traces} traces, {n} files: root copy to the bucket {wall:.1f} s ({cpu:.1f} s CPU)"
        )
        for name, sql in QUERIES.items():
            here, there = (best(env, "--data", r, "sql", sql) for r in (str(local.root), url))
            same = "same rows" if here[2] == there[2] else "ROWS DIFFER"
            print(
                f"sql {name}: local {here[0]:.2f} s ({here[1]:.2f} CPU), bucket {there[0]:.2f} s "
                f"({there[1]:.2f} CPU), x{there[0] / here[0]:.1f}; {same}"
            )
        here = run(env, "--data", str(local.root), "train")
        there = run(env, "--data", url, "train")
        copy = Path(tmp) / "back"
        run(env, "root", "copy", url, str(copy))
        same = (
            "byte-identical models"
            if files(copy / "models") == files(local.models)
            else "MODELS DIFFER"
        )
        print(
            f"train: local {here[0]:.1f} s, bucket {there[0]:.1f} s, x{there[0] / here[0]:.1f}; {same}"
        )
        pages = {}
        for key, root in (("local", str(local.root)), ("bucket", url)):
            out = Path(tmp) / f"report-{key}"
            wall, cpu, _ = run(env, "--data", root, "report", "--out", str(out))
            doc = files(out)
            doc["index.html"] = doc["index.html"].replace(url.encode(), str(local.root).encode())
            pages[key] = (wall, doc)
        same = "same pages" if pages["local"][1] == pages["bucket"][1] else "PAGES DIFFER"
        print(f"report: local {pages['local'][0]:.1f} s, bucket {pages['bucket'][0]:.1f} s; {same}")
    print(machine())
    return 0


if __name__ == "__main__":
    sys.exit(main())
