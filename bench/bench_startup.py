"""Start-up of the command line (issue 26): whole-process wall times, best of --repeat, of
``sitcost --help``, ``sitcost sql "select 1"`` over a dataset and ``sitcost sql --help``,
against ``python -c "import duckdb"`` in the same run (the ratio is what carries from one
machine, or one load, to another), and the CPU seconds (user + system) of the same runs: on a
shared machine the wall time waits for the CPU, and the CPU time is close to what an idle
machine's wall time would be. Target: each sitcost command under 0.5 s on an idle machine.
Run: ``python bench/bench_startup.py [--data data/default] [--repeat 7]``; without a processed
dataset at --data it uses an empty data root (no world files, no compacted layer to list).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import machine, timed_run

from pipeline.core.paths import REPO

TARGET_S = 0.5


def wall(cmd: list[str], repeat: int) -> tuple[float, float]:
    """The fastest of ``repeat`` runs of ``cmd`` to its end: (wall, CPU user + system), s."""
    runs = [timed_run(cmd) for _ in range(repeat)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO / "data" / "default"), help="a processed dataset")
    ap.add_argument("--repeat", type=int, default=7, help="runs of each command (best is kept)")
    args = ap.parse_args()
    print(machine())
    sitcost = str(Path(sys.executable).parent / "sitcost")
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as empty:
        data = Path(args.data)
        if not (data / "compact").is_dir():
            print(f"{data}: not a processed dataset; using an empty data root")
            data = Path(empty)
        commands = {
            "python -c 'import duckdb'": [sys.executable, "-c", "import duckdb"],
            "sitcost --help": [sitcost, "--help"],
            "sitcost sql --help": [sitcost, "sql", "--help"],
            'sitcost sql "select 1"': [sitcost, "--data", str(data), "sql", "select 1"],
        }
        wall(commands["sitcost --help"], 1)  # bytecode caches written, files in the page cache
        times = {name: wall(cmd, args.repeat) for name, cmd in commands.items()}
    base = times["python -c 'import duckdb'"][0]
    for name, (t, cpu) in times.items():
        verdict = "" if name.startswith("python") else ("  ok" if t < TARGET_S else "  SLOW")
        print(
            f"  {name:28} {t:6.3f} s wall ({t / base:4.1f}x import duckdb), "
            f"{cpu:6.3f} s CPU{verdict}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
