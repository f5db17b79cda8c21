"""Fleet-scale tables (issue 16): the compacted layer against one Parquet file per table.

Builds synthetic datasets of N traces from a processed dataset's real partitions: every staging
partition and raw file of trace ``syn-<i>`` is a hard link to those of source trace ``i mod S``
(its traces row and manifests are written anew: they name its file and id), then compacts them.
For each N it times, in the same run, on the compacted layer (db.connect), on the staging layer
(only up to --staging-max traces: it opens every partition) and on the baseline (the same rows,
one Parquet file per table):
the events group-by, a one-trace filter, a beliefs aggregate, the training query, opening the
SQL shell, and the events group-by and the one-trace filter as a user runs them: the whole
``sitcost sql`` process against a bare Python + DuckDB process over the single file (wall and
CPU seconds: on a shared machine the wall time waits for a CPU); then ``make process`` once (it
writes the processed index, or reads it), a no-op ``make process``, adding one trace (``make
process``: all stages and the compaction), the compaction of that one trace alone, and removing
it again. Wall and CPU seconds (make and its children): on a shared machine the CPU time is what
the work costs; each figure's line ends with the load average. Targets at 100,000 traces, each
printed as met or missed: the ``sitcost sql`` group-by within 2x of the bare process, the no-op
make under 5 s, adding a trace under 10 s. Also the disk of the compacted layer vs
staging. Run: ``python bench/bench_fleet.py --sizes 1000,10000 [--source data/default]
[--jobs 2] [--cache /work/fleet]`` after ``make data process``; needs about 60 KiB of new disk
(the compacted layer and the baseline included) and a dozen inodes per trace. With --cache the datasets (and baselines) are kept and the next
run starts from them (the dataset as built: the added trace is removed again); --no-make skips
the make timings.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from common import best_of, load, machine, timed_run

from pipeline.core import tables
from pipeline.core.manifest import Manifest, read_manifest, write_manifest
from pipeline.core.paths import REPO, DataPaths
from pipeline.formats import compact, db
from pipeline.interfaces.sql_shell import open_readonly
from pipeline.wiring.index import index_file
from pipeline.wiring.run import STAGES, local_mapper

QUERIES = {
    "events group-by": "select arc, count(*) as n, avg(weight) as w from events group by arc",
    "one-trace filter": "select count(*), avg(commanded_speed_cm_s) from steps where trace = $t",
    "beliefs aggregate": "select step % 10 as s, count(*), max(prob) from beliefs group by s",
}
ONE_TRACE = "syn-000123"


def build(source: DataPaths, root: Path, n: int) -> DataPaths:
    """N synthetic traces hard-linked from the source's partitions and raw files, with their own
    traces rows and manifests (naming their raw file and id)."""
    dp = DataPaths(root)
    srcs = sorted(p.name.removeprefix("trace=") for p in source.traces.glob("trace=*"))
    rows = {s: pq.read_table(tables.partition_file(source.traces, s)) for s in srcs}
    manifests: dict[tuple[str, str], Manifest | None] = {}
    dp.worlds.mkdir(parents=True, exist_ok=True)
    for w in source.worlds.glob("*.yaml"):  # the stored worlds the later stages read
        os.link(w, dp.worlds / w.name)
    for i in range(n):
        src, trace = srcs[i % len(srcs)], f"syn-{i:06d}"
        for table in compact.TABLES:
            f = tables.partition_file(source.root / table, src)
            if f.exists() and table != "traces":
                out = tables.partition_file(dp.root / table, trace)
                out.parent.mkdir(parents=True, exist_ok=True)
                os.link(f, out)
        row = rows[src].set_column(0, "file", pa.array([f"raw/{trace}.mcap"]))
        out = tables.partition_file(dp.traces, trace)
        out.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(row, out, compression="zstd")
        dp.raw.mkdir(parents=True, exist_ok=True)
        os.link(source.raw / f"{src}.mcap", dp.raw / f"{trace}.mcap")
        for stage in STAGES:  # its own manifests: a manifest names its trace
            m = manifests.setdefault((stage, src), read_manifest(source, stage, src))
            assert m is not None, f"{src}: no {stage} manifest"
            write_manifest(dp, dataclasses.replace(m, trace=trace))
    return dp


def baseline(dp: DataPaths, out: Path) -> duckdb.DuckDBPyConnection:
    """The compacted rows of every table in one Parquet file each (in the same order and row
    groups), and views over them."""
    out.mkdir(parents=True, exist_ok=True)
    for table in compact.TABLES:
        # written leaf by leaf: 100,000 traces' beliefs do not fit in memory at once; the same
        # row groups as the segments, so the comparison is of file counts alone
        with pq.ParquetWriter(
            out / f"{table}.parquet", compact.segment_schema(table), compression="zstd"
        ) as w:
            for f in compact.table_files(dp, table):
                w.write_table(pq.read_table(f), row_group_size=compact.ROW_GROUP)
    return baseline_views(out)


def baseline_views(folder: Path) -> duckdb.DuckDBPyConnection:
    """Views over the single files, and the views over the tables that db.connect adds."""
    con = duckdb.connect(":memory:")
    con.execute("set TimeZone = 'UTC'")
    for table in compact.TABLES:
        f = str(folder / f"{table}.parquet")
        con.sql("select * from read_parquet($f)", params={"f": f}).create_view(table)
    for name in db.STAGING:
        con.sql(db.sql_text(name)).create_view(name)
    return con


def timed_queries(con: duckdb.DuckDBPyConnection) -> dict[str, float]:
    out = {}

    def run(sql: str, params: dict[str, object] | None) -> None:
        con.sql(sql, params=params).fetchall()

    for name, sql in QUERIES.items():
        params: dict[str, object] | None = {"t": ONE_TRACE} if "$t" in sql else None
        out[name] = best_of(lambda s=sql, p=params: run(s, p))  # type: ignore[misc]
    training = db.sql_text("training_set")
    out["training query"] = best_of(
        lambda: con.sql(training, params={"min_events": 25, "half_life_days": None}).fetchall()
    )
    return out


def whole_process(root: Path, single: Path, name: str) -> dict[str, tuple[float, float]]:
    """QUERIES[name] as a user runs it, best of 5: (wall s, CPU s) of the whole ``sitcost sql``
    process and of a bare Python + DuckDB process over the single file of its table."""
    sql = QUERIES[name].replace("$t", f"'{ONE_TRACE}'")
    table = sql.split(" from ")[1].split()[0]
    sitcost = [str(Path(sys.executable).parent / "sitcost"), "--data", str(root), "sql", sql]
    bare = (
        "import duckdb, sys; duckdb.sql(sys.argv[1].replace(' from ' + sys.argv[2], "
        "' from read_parquet(' + repr(sys.argv[3]) + ')')).fetchall()"
    )
    plain = [sys.executable, "-c", bare, sql, table, str(single / f"{table}.parquet")]

    def best(cmd: list[str]) -> tuple[float, float]:
        runs = [timed_run(cmd) for _ in range(5)]
        return min(r[0] for r in runs), min(r[1] for r in runs)

    return {"sitcost": best(sitcost), "bare": best(plain)}


def make(root: Path, *targets: str) -> tuple[float, float]:
    """Wall time and CPU time (user + system, of make and its children) of one make, s.

    On a shared machine the CPU time says what the work costs when the wall time waits.
    """
    cmd = ["make", "--no-print-directory", "-o", str(REPO / ".venv" / ".installed")]
    wall, cpu, _ = timed_run([*cmd, f"DATA={root}", *targets], cwd=REPO)
    return wall, cpu


def disk(folder: Path) -> tuple[int, int]:
    """(bytes of the files, files) under folder; a hard link counts as the file it names."""
    size = count = 0
    for dirpath, _, names in os.walk(folder):
        for name in names:
            size += os.stat(os.path.join(dirpath, name)).st_size
            count += 1
    return size, count


def run_size(
    source: DataPaths,
    tmp: Path,
    n: int,
    staging_max: int,
    cached: bool,
    jobs: int,
    no_make: bool = False,
) -> None:
    root = tmp / f"fleet-{n}"
    single = tmp / f"single-{n}"
    built = root / ".bench-built"
    dp = DataPaths(root)
    if cached and built.exists():
        print(f"\n== {n} traces: reused the dataset built and compacted in {built.read_text()}")
        con = baseline_views(single)
    else:
        shutil.rmtree(root, ignore_errors=True)
        t0 = time.perf_counter()
        dp = build(source, root, n)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = compact.compact(dp, mapper=local_mapper(jobs))
        t_compact = time.perf_counter() - t0
        print(
            f"\n== {n} traces: built in {t_build:.1f} s, first (full) compaction "
            f"{t_compact:.1f} s on {jobs} processes, {res.leaves_written} leaves"
        )
        con = baseline(dp, single)
        built.write_text(f"{t_build:.1f} s (build) and {t_compact:.1f} s (first compaction)")
    base = timed_queries(con)
    ours = timed_queries(db.connect(dp))
    staged = timed_queries(db.connect(dp, "staging")) if n <= staging_max else {}
    for name in base:
        extra = (
            f"  staging {staged[name]:8.4f} s ({staged[name] / base[name]:6.1f}x)" if staged else ""
        )
        print(
            f"  {name:18} single file {base[name]:8.4f} s  compacted {ours[name]:8.4f} s "
            f"({ours[name] / base[name]:5.2f}x){extra}"
        )
    t_open = best_of(lambda: open_readonly(dp).sql("select 1").fetchall())
    t_open_base = best_of(lambda: baseline_open(single))
    print(
        f"  {'open the SQL shell':18} single file {t_open_base:8.4f} s  compacted "
        f"{t_open:8.4f} s ({t_open / t_open_base:5.2f}x)"
    )
    for name in ("events group-by", "one-trace filter"):
        got = whole_process(root, single, name)
        (w_cli, c_cli), (w_bare, c_bare) = got["sitcost"], got["bare"]
        print(
            f"  sitcost sql, {name} (whole process): bare python+duckdb, single file "
            f"{w_bare:.3f} s wall / {c_bare:.3f} s CPU  sitcost sql {w_cli:.3f} s wall / "
            f"{c_cli:.3f} s CPU ({w_cli / w_bare:4.2f}x wall, {c_cli / c_bare:4.2f}x CPU) "
            f"[{load()}]"
        )
        if n >= 100_000 and name == "events group-by":
            print(f"  target at {n} traces: sql group-by within 2x one file: ", end="")
            print(verdict(w_cli / w_bare, c_cli / c_bare, 2).replace("time", "ratio"))
    if not no_make:
        make_timings(source, dp, n)
    c_size, c_files = disk(dp.compact)
    s_size = s_files = 0
    for table in compact.TABLES:
        if (dp.root / table).is_dir():
            a, b = disk(dp.root / table)
            s_size, s_files = s_size + a, s_files + b
    print(
        f"  disk: compacted {c_size / 2**20:.1f} MiB in {c_files} files, staging "
        f"{s_size / 2**20:.1f} MiB in {s_files} files ({c_size / s_size:.2f}x)"
    )
    if not cached:
        shutil.rmtree(root)
        shutil.rmtree(single)


def make_timings(source: DataPaths, dp: DataPaths, n: int) -> None:
    """``make process`` first, no-op, adding one trace and removing it again; the compaction of
    one changed trace alone."""
    root = dp.root
    (root / ".stamps" / "processed").unlink(missing_ok=True)  # make runs sitcost process
    fresh = not index_file(dp).exists()
    t_first, c_first = make(root, "process", "JOBS=2")  # every trace checked: 2 processes
    t_noop, c_noop = min(make(root, "process") for _ in range(2))
    print(
        f"  make process: first {t_first:.1f} s wall / {c_first:.1f} s CPU "
        f"({'every manifest read, the processed index written' if fresh else 'from the index'})"
        f", no-op {t_noop:.2f} s wall / {c_noop:.2f} s CPU [{load()}]"
    )
    src = sorted(source.raw.glob("*.mcap"))[0]
    # a copy (a new file with its own mtime) whose id falls inside a full leaf: the leaf's
    # traces are rewritten, as for the worst case of a fleet's new trace
    new = root / "raw" / f"syn-{n // 2:06d}b.mcap"
    shutil.copy(src, new)
    t_add, c_add = make(root, "process")
    assert new.stem in compact.traces(dp)
    print(
        f"  add one trace (make process: stages + compaction): {t_add:.1f} s wall / "
        f"{c_add:.1f} s CPU [{load()}]"
    )
    t_one, c_one = compact_one(dp, new.stem)
    print(
        f"  compaction of one changed trace (its leaf rewritten): {t_one:.2f} s wall / "
        f"{c_one:.2f} s CPU [{load()}]"
    )
    new.unlink()  # and back to the dataset as built, for the next run
    t_rm, c_rm = make(root, "process")
    assert new.stem not in compact.traces(dp)
    print(f"  remove it again (make process): {t_rm:.1f} s wall / {c_rm:.1f} s CPU [{load()}]")
    if n >= 100_000:
        print(
            f"  targets at {n} traces: no-op make <= 5 s: {verdict(t_noop, c_noop, 5)}; "
            f"one new trace <= 10 s: {verdict(t_add, c_add, 10)}"
        )


def verdict(wall: float, cpu: float, limit: float) -> str:
    """Whether a timing meets its limit, s: by wall time, or else by CPU time (a shared
    machine's wall time also waits for a CPU)."""
    if wall <= limit:
        return "met"
    return "met by CPU time (wall time waited)" if cpu <= limit else "MISSED"


def compact_one(dp: DataPaths, trace: str) -> tuple[float, float]:
    """Wall and CPU seconds (this process) of compacting the root after one trace's staging
    changed: its dirty mark, as a stage's write leaves it, then compact.compact."""
    tables.mark_dirty(dp.traces, trace)
    c0, t0 = time.process_time(), time.perf_counter()
    res = compact.compact(dp)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert res.changed == 1 and res.leaves_written >= 1, res
    return wall, cpu


def baseline_open(folder: Path) -> None:
    baseline_views(folder).sql("select 1").fetchall()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=str(REPO / "data" / "default"))
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--staging-max", type=int, default=10000)
    ap.add_argument("--tmp", default=str(REPO / "data"), help="where the datasets go (same fs)")
    ap.add_argument("--jobs", type=int, default=1, help="processes of the first compaction")
    ap.add_argument("--no-make", action="store_true", help="only the queries, not make process")
    ap.add_argument(
        "--cache",
        help="keep the datasets (and their baselines) in this folder and reuse them next time",
    )
    args = ap.parse_args()
    source = DataPaths(Path(args.source))
    if not (source.traces.is_dir() and source.raw.is_dir()):
        print(f"{source.root}: not a processed dataset; run `make data process` first")
        return 1
    print(machine())
    sizes = [int(x) for x in args.sizes.split(",")]
    if args.cache:
        Path(args.cache).mkdir(parents=True, exist_ok=True)
        for n in sizes:
            run_size(source, Path(args.cache), n, args.staging_max, True, args.jobs, args.no_make)
        return 0
    with tempfile.TemporaryDirectory(dir=args.tmp, prefix="bench-fleet-") as tmp:
        for n in sizes:
            run_size(source, Path(tmp), n, args.staging_max, False, args.jobs, args.no_make)
    return 0


if __name__ == "__main__":
    sys.exit(main())
