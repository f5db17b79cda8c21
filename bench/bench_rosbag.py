"""Ingest throughput of ROS 2 bags, messages/s, against the rosbags library's own read +
deserialize of the same bags, in the same run.

Baseline: ``rosbags.highlevel.AnyReader`` over each rosbag2 folder, ``deserialize`` of every
message (types from the bag's own schemas, as the library does it). Ours: ``read_bag`` (the
reader alone: the needed topics decoded, particle clouds as NumPy arrays) and ``ingest_bag``
(reader, particles binned into states, actions, the staging tables written as Parquet).
Target: ingest / baseline >= 1. Bags: the depot recipe's first ``--bags`` runs (simulated into
data/depot/raw if missing). Run: ``python bench/bench_rosbag.py``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).parent))
from common import best_of, machine

from pipeline.core.paths import REPO, DataPaths
from pipeline.formats.rosbag import load_config, read_bag
from pipeline.model.datasets import load_recipe
from pipeline.stages.ingest.bag import ingest_bag
from pipeline.wiring.run import simulate_dataset


def library_read(bags: list[Path]) -> int:
    """Every message of every bag read and deserialized by rosbags; returns the count."""
    n = 0
    for b in bags:
        with AnyReader([b]) as r:
            for conn, _, raw in r.messages():
                r.deserialize(raw, conn.msgtype)
                n += 1
    return n


def our_read(bags: list[Path]) -> int:
    cfg = load_config()
    return sum(read_bag(b, cfg).messages for b in bags)


def our_ingest(bags: list[Path], root: Path) -> None:
    dp = DataPaths(root)
    for b in bags:
        m = ingest_bag(b, dp)
        assert m.status == "ok", m.reason


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bags", type=int, default=8, help="how many depot bags (8)")
    ap.add_argument("--repeat", type=int, default=3, help="timings per variant, best kept (3)")
    args = ap.parse_args()
    print(machine())
    raw = REPO / "data" / "depot" / "raw"
    recipe = load_recipe("depot")
    wanted = [f"depot-{i:04d}" for i in range(args.bags)]
    simulate_dataset(recipe, raw, traces=wanted, jobs=1)
    bags = [raw / t for t in wanted]
    size = sum(f.stat().st_size for b in bags for f in b.iterdir())
    n = library_read(bags)
    assert our_read(bags) == n, "both read every message"
    base = best_of(lambda: library_read(bags), args.repeat)
    ours = best_of(lambda: our_read(bags), args.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        full = best_of(lambda: our_ingest(bags, Path(tmp)), args.repeat)
    print(f"bags: {len(bags)} depot bags, {n} messages, {size / 1e6:.1f} MB")
    print(f"rosbags AnyReader read + deserialize: {base:.3f} s, {n / base:,.0f} messages/s")
    print(
        f"sitcost read_bag:                     {ours:.3f} s, {n / ours:,.0f} messages/s, "
        f"ratio {base / ours:.2f}"
    )
    print(
        f"sitcost ingest_bag (tables written):  {full:.3f} s, {n / full:,.0f} messages/s, "
        f"ratio {base / full:.2f} (target >= 1)"
    )
    return 0 if base / full >= 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
