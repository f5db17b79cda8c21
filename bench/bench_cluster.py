"""Benchmark: the per-trace stages of the paper-scale dataset on one machine and on a Dask cluster.

Runs ``process`` over the first N traces of the ``paper`` recipe (default 60 of 651; ``--traces
651`` for all of them) four ways, each into a fresh data root: single-machine ``process_traces``
with jobs=1 (the baseline) and jobs=2, and ``process_traces_on_cluster`` on a local cluster of 1
and of 2 worker processes (one thread each). Prints wall times, the cluster's start-up time, the
speed-up of 2 workers over 1, the overhead of 1 worker over jobs=1, the bytes read and written per
trace, and checks that every output file is byte-identical across the four runs.

    .venv/bin/python bench/bench_cluster.py [--traces N] [--work DIR]
    .venv/bin/python bench/bench_cluster.py --bucket [--traces N]

``--bucket`` runs instead on a data root on a real S3 server (moto's server mode on 127.0.0.1):
one local process on a local root (the baseline), one local process on the bucket (jobs=1 and
jobs=2), and an external cluster (``dask scheduler`` and 2 ``dask worker`` processes, each in a
folder of its own, sharing none with the client) on the bucket; checks that the three bucket
runs write the same objects and that their Parquet is the local run's.

Scaling to hundreds of workers and object storage (what each task moves, where it will bind):

- One task per trace. A task reads its raw MCAP once (~0.3 MB for a paper trace), reads back its
  own steps/beliefs partitions between stages, and writes 6 Parquet partitions + 3 manifests
  (~0.2 MB, printed below). Tasks never read each other's outputs; the only shared file is the
  world spec, written once per world hash with identical bytes. Only manifests (a few hundred
  bytes) travel through the scheduler, so the scheduler sees ~1 small message per trace-second.
- Dask's scheduler costs about a millisecond per task; with tasks of ~1-2 s one scheduler keeps
  on the order of a thousand workers busy. It is not the bottleneck.
- The bottleneck at hundreds of workers is the shared store: ~9 file creates, 9 renames and
  ~20 stats per trace land on one metadata server (NFS/Lustre), and the client stats every raw
  file to build task keys. On object storage there is no rename: each partition must become one
  PUT (atomic per object) and the manifest, written last, stays the commit marker; the file key
  (size:mtime) becomes the object's ETag; the data root must be a URL the workers can write, so
  ``tables``/``manifest`` would go through fsspec/pyarrow.fs rather than ``os.replace``.
- Downstream, training reads every events partition: at 1e5 traces that is 1e5 small Parquet
  objects, so a compaction of the events table (one file per day or per 1000 traces) before the
  DuckDB queries is what keeps training I/O bound by bytes rather than by requests.
- Outputs stay byte-identical only if every worker has the same versions of the packages that
  write them (pyarrow records its version in each Parquet footer); ``check_workers`` refuses a
  cluster that differs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).parents[1]))  # tests: the S3 server, the external cluster
from common import machine

from pipeline.core.paths import REPO, DataPaths
from pipeline.core.store import Store
from pipeline.model.datasets import load_recipe, runs
from pipeline.wiring.cluster import dask_client, process_traces_on_cluster
from pipeline.wiring.run import Settings, process_traces, simulate_dataset


def raw_files(n: int, raw: Path) -> list[Path]:
    """The first n paper traces in raw, simulating the missing ones (2 processes)."""
    wanted = [r.trace for r in runs(load_recipe("paper"))][:n]
    t0 = time.perf_counter()
    made = simulate_dataset(load_recipe("paper"), raw, traces=wanted, jobs=2)
    if made:
        print(f"simulated {len(made)} traces in {time.perf_counter() - t0:.1f} s", flush=True)
    return [raw / f"{t}.mcap" for t in wanted]


def output_files(root: Path) -> dict[str, bytes]:
    """Every output file under a data root by relative path (temporary files left out)."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp")
    }


def fresh(root: Path) -> DataPaths:
    shutil.rmtree(root, ignore_errors=True)
    return DataPaths(root)


def timed_single(root: Path, files: list[Path], jobs: int) -> float:
    dp = fresh(root)
    t0 = time.perf_counter()
    process_traces(dp, files, Settings(), jobs=jobs, progress=False)
    return time.perf_counter() - t0


def timed_cluster(root: Path, files: list[Path], workers: int) -> tuple[float, float]:
    """(start-up s, processing s) on a fresh local cluster of ``workers`` processes."""
    dp = fresh(root)
    t0 = time.perf_counter()
    with dask_client(f"local:{workers}") as client:
        address = client.scheduler_info()["address"]
        t1 = time.perf_counter()
        process_traces_on_cluster(dp, files, Settings(), address, progress=False)
        t2 = time.perf_counter()
    return t1 - t0, t2 - t1


def bucket_objects(store: Store) -> dict[str, bytes]:
    """Every object of a bucket root but its raw inputs, by name."""
    return {n: store.read_bytes(n) for n in store.list() if not n.startswith("raw/")}


def parquet_files(root: Path) -> dict[str, bytes]:
    """Every Parquet file of a local root but the processed index (its stats are the files')."""
    return {
        k: v
        for k, v in output_files(root).items()
        if k.endswith(".parquet") and k != "manifests/processed.parquet"
    }


def bench_bucket(files: list[Path], work: Path, env: dict[str, str]) -> bool:
    """The --bucket runs on the S3 server ``env`` points at (already in os.environ: a process
    pool started before would not see it); True when their outputs agree."""
    import tempfile

    from pipeline.wiring.bucket import process_store
    from pipeline.wiring.cluster import process_store_on_cluster
    from tests.cluster_harness import clean_environ, external_cluster
    from tests.s3server import environ_with, make_bucket

    n = len(files)
    # the baseline's raw files inside its root, as on the bucket (tables name them relative to it)
    dp = fresh(work / "local-raw-inside")
    dp.raw.mkdir(parents=True)
    for f in files:
        os.link(f, dp.raw / f.name)
    t0 = time.perf_counter()
    process_traces(dp, sorted(dp.raw.iterdir()), Settings(), jobs=1, progress=False)
    single = time.perf_counter() - t0
    print(
        f"local root, one process, jobs=1: {single:7.1f} s  ({n / single:.2f} traces/s)  [baseline]"
    )
    runs: dict[str, Store] = {}
    times: dict[str, float] = {}

    def bucket(name: str) -> Store:
        make_bucket(env, name)
        store = runs[name] = Store(f"s3://{name}/root")
        for f in files:
            store.put(f, f"raw/{f.name}")
        return store

    for jobs in (1, 2):
        store = bucket(f"bench-jobs-{jobs}")
        t0 = time.perf_counter()
        process_store(store, Settings(), jobs=jobs, progress=False)
        times[f"jobs={jobs}"] = t = time.perf_counter() - t0
        print(f"bucket, one process, jobs={jobs}:   {t:7.1f} s  ({n / t:.2f} traces/s)")
    base = Path(tempfile.mkdtemp(prefix="sitcost-bench-dask-"))
    try:
        t0 = time.perf_counter()
        with external_cluster(base, environ_with({**clean_environ(), **env})) as c:
            start = time.perf_counter() - t0
            store = bucket("bench-dask-2")
            t0 = time.perf_counter()
            process_store_on_cluster(store, Settings(), c.address, progress=False)
            times["dask"] = t = time.perf_counter() - t0
        print(
            f"bucket, external dask, 2 workers: {t:7.1f} s  ({n / t:.2f} traces/s), "
            f"cluster start {start:.1f} s"
        )
    finally:
        shutil.rmtree(base, ignore_errors=True)
    print(f"2 dask workers on the bucket vs the local baseline:   {single / times['dask']:.2f}x")
    print(
        f"2 dask workers vs one process jobs=1, both on the bucket: {times['jobs=1'] / times['dask']:.2f}x"
    )
    print(
        f"2 dask workers vs one process jobs=2, both on the bucket: {times['jobs=2'] / times['dask']:.2f}x"
    )
    got = {name: bucket_objects(s) for name, s in runs.items()}
    want = got["bench-jobs-1"]
    same = all(g == want for g in got.values())
    local = parquet_files(dp.root)
    like_local = {k: v for k, v in want.items() if k in local} == local
    print(f"the three bucket runs wrote the same objects ({len(want)}): {same}")
    print(f"their Parquet objects are the local run's ({len(local)} files): {like_local}")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return same and like_local


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--traces", type=int, default=60, help="first N of the 651 paper traces")
    ap.add_argument(
        "--work",
        type=Path,
        default=REPO / "data" / "bench-cluster",
        help="scratch folder for the data roots",
    )
    ap.add_argument(
        "--raw",
        type=Path,
        default=None,
        help="folder of paper MCAP traces, missing ones simulated (<work>/raw)",
    )
    ap.add_argument(
        "--bucket", action="store_true", help="on a real S3 server, with an external cluster"
    )
    args = ap.parse_args()
    if args.bucket:
        from tests.s3server import s3_server

        with s3_server() as env:
            os.environ.update(env)
            return run(args, env)
    return run(args, None)


def run(args: argparse.Namespace, env: dict[str, str] | None) -> int:
    files = raw_files(args.traces, args.raw or args.work / "raw")
    n = len(files)
    print(machine())
    print(
        f"dataset: paper, first {n} of 651 traces, {sum(f.stat().st_size for f in files) / n / 1e6:.2f} MB MCAP per trace"
    )
    if env is not None:
        return 0 if bench_bucket(files, args.work, env) else 1

    single1 = timed_single(args.work / "single-1", files, 1)
    print(f"single machine, jobs=1:   {single1:7.1f} s  ({n / single1:.2f} traces/s)  [baseline]")
    single2 = timed_single(args.work / "single-2", files, 2)
    print(f"single machine, jobs=2:   {single2:7.1f} s  ({n / single2:.2f} traces/s)")
    start1, one = timed_cluster(args.work / "cluster-1", files, 1)
    print(
        f"dask, 1 worker:           {one:7.1f} s  ({n / one:.2f} traces/s), "
        f"cluster start {start1:.1f} s"
    )
    start2, two = timed_cluster(args.work / "cluster-2", files, 2)
    print(
        f"dask, 2 workers:          {two:7.1f} s  ({n / two:.2f} traces/s), "
        f"cluster start {start2:.1f} s"
    )
    print(f"speed-up, 2 workers vs 1:             {one / two:.2f}x")
    print(f"speed-up, jobs=2 vs jobs=1:           {single1 / single2:.2f}x")
    print(
        f"overhead, 1 worker vs jobs=1:         {(one / single1 - 1) * 100:+.1f} % "
        f"({(one - single1) / n * 1000:+.0f} ms per trace; start-up not included)"
    )
    print(f"overhead, 2 workers vs jobs=2:        {(two / single2 - 1) * 100:+.1f} %")

    want = output_files(args.work / "single-1")
    same = all(output_files(args.work / r) == want for r in ("single-2", "cluster-1", "cluster-2"))
    written = sum(len(b) for b in want.values())
    print(
        f"per trace: read {sum(f.stat().st_size for f in files) / n / 1e3:.0f} kB MCAP, wrote "
        f"{len(want) / n:.1f} files, {written / n / 1e3:.0f} kB"
    )
    print(f"outputs byte-identical across the four runs ({len(want)} files): {same}")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
