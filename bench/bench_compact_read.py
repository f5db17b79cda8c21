"""Reading one leaf's staging partitions, per table, three ways: the DuckDB scan a compaction
uses (compact._staging_rows), pyarrow.parquet.read_table per file, and one pyarrow.dataset over
the leaf's files; then the whole segment write of that leaf. CPU seconds of this process (all
threads), so that a loaded machine changes them less than wall time.

Run: ``python bench/bench_compact_read.py DATA_ROOT`` on a compacted data root (for instance a
dataset bench_fleet.py keeps with --cache).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.dataset as ds
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from common import machine

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact


def cpu(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    args = ap.parse_args()
    dp = DataPaths(Path(args.root))
    v = compact.read_version(dp)
    if v is None:
        print(f"{dp.root}: no compacted version; run bench_fleet.py or `sitcost compact` first")
        return 1
    _, leaf = sorted(v.leaves.items())[0]
    members = tuple(compact._index(dp, leaf.index))
    print(machine())
    print(f"one leaf of {len(members)} traces, CPU s:")
    for table in compact.TABLES:
        files = [tables.partition_file(dp.root / table, t) for t in members]
        files = [f for f in files if f.exists()]
        if not files:
            continue
        duck = cpu(lambda: compact._staging_rows(table, files))  # noqa: B023
        each = cpu(lambda: [pq.read_table(f) for f in files])  # noqa: B023
        one = cpu(lambda: ds.dataset([str(f) for f in files], format="parquet").to_table())  # noqa: B023
        task = compact.SegmentTask(dp.root, table, (), (), members)
        whole = cpu(lambda: compact.write_segment(task))  # noqa: B023
        print(
            f"  {table:10} {len(files)} files: DuckDB scan {duck:.2f}, read_table per file "
            f"{each:.2f}, one pyarrow.dataset {one:.2f}; segment write {whole:.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
