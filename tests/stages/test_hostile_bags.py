"""Hostile ROS 2 bags and YAML (issue 28): each case of tests/hostile_bags.py beside a good bag.
Every case ends rejected or salvaged with its one-line reason, its ingest runs in a process
whose address space is capped at 1 GiB, and the good bag's events are byte-identical to those
of the good bag processed alone."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.paths import REPO, DataPaths
from pipeline.stages.ingest import ingest_trace
from pipeline.stages.ingest.common import MAX_REASON
from pipeline.wiring import index
from pipeline.wiring.run import Settings, process_traces, raw_files
from tests.hostile_bags import BOMB, CASES, SAME_AS_GOOD
from tests.nav2_bags import straight_run

LIMIT = 1 << 30  # bytes of address space the ingest process may use
# the ingest stage alone, in a fresh process capped before it imports anything (numba, which
# the later stages use, maps more than that on its own; polars' and glibc's per-thread
# reservations are kept small so that the cap measures what the input makes it allocate)
_INGEST = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
from pathlib import Path
from pipeline.core.paths import DataPaths
from pipeline.stages.ingest import ingest_trace
dp = DataPaths(Path(sys.argv[1]))
out = {{}}
for f in sys.argv[2:]:
    m = ingest_trace(Path(f), dp)
    out[m.trace] = [m.status, m.reason]
print(json.dumps(out))
"""
_ENV = {"POLARS_MAX_THREADS": "1", "OMP_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "2"}


def _events(dp: DataPaths, trace: str) -> bytes:
    return tables.partition_file(dp.events, trace).read_bytes()


def _reasons(dp: DataPaths) -> dict[str, str]:
    df = pl.read_parquet(dp.rejects / "**" / "*.parquet", hive_partitioning=True)
    return {r["trace"]: r["reason"] for r in df.iter_rows(named=True)}


@pytest.fixture(scope="module")
def alone(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The good bag processed alone."""
    dp = DataPaths(tmp_path_factory.mktemp("alone") / "d")
    straight_run().write_rosbag2(dp.raw / "good")
    ran = process_traces(dp, raw_files(dp.raw), Settings(), progress=False)
    assert {m.status for m in ran} == {"ok"}, [m.reason for m in ran]
    return dp


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> tuple[DataPaths, dict[str, list[str]]]:
    """A data root of the good bag and every case; their ingest outcomes under the cap."""
    dp = DataPaths(tmp_path_factory.mktemp("hostile") / "d")
    straight_run().write_rosbag2(dp.raw / "good")
    # ingest holds about 3-4 times the bytes it decodes; the default cap (128 MiB) is for a
    # process of its own, this one's fits the 1 GiB cap with what the imports map (~0.7 GiB)
    (dp.root / "rosbag.yaml").write_text(f"max_bag_bytes: {32 << 20}\n")
    for name, make in {**{k: c.make for k, c in CASES.items()}, **SAME_AS_GOOD}.items():
        made = make(dp.root / "cases" / name / "raw")
        made.rename(dp.raw / f"{name}{made.suffix}")
    code = _INGEST.format(limit=LIMIT)
    run = subprocess.run(
        [sys.executable, "-c", code, str(dp.root), *raw_files(dp.raw)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, **_ENV},
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    return dp, json.loads(run.stdout)


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_hostile_bag_is_its_own_one_line_reject(
    hostile: tuple[DataPaths, dict[str, list[str]]], name: str
) -> None:
    dp, outcome = hostile
    case = CASES[name]
    status, _ = outcome[name]
    reason = _reasons(dp)[name]
    assert status == case.status, reason
    assert all(w in reason for w in case.words), reason
    assert "\n" not in reason and len(reason) <= MAX_REASON, reason
    assert "memory" not in reason and "Error" not in reason, reason  # no internal fault
    assert reason.startswith(f"raw/{name}"), reason
    assert outcome["good"] == ["ok", ""]


def test_the_good_bag_beside_them_gives_the_same_events(
    hostile: tuple[DataPaths, dict[str, list[str]]], alone: DataPaths
) -> None:
    dp, _ = hostile
    ran = process_traces(dp, raw_files(dp.raw), Settings(), progress=False)
    assert not [m for m in ran if m.stage == "process"]  # no stage raised
    assert _events(dp, "good") == _events(alone, "good")
    steps = tables.read_partition("steps", alone.steps, "good")
    for name in SAME_AS_GOOD:  # a repeated message is the same sample, not a clock jump
        assert tables.read_partition("steps", dp.steps, name).equals(steps), name
    assert (
        not (dp.root / "outside").exists()
        or not tables.partition_file(dp.traces, "path-parent").exists()
    )


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("frames: map\n", "frames must be a mapping"),
        ("topics: [a, b]\n", "topics must be a mapping"),
        ("nominal_speed_m_s: -1\n", "nominal_speed_m_s is -1"),
        ("nominal_speed_m_s: 0\n", "nominal_speed_m_s is 0"),
        ("nominal_speed_m_s: .nan\n", "nominal_speed_m_s is nan"),
        ("max_gap_s: fast\n", "max_gap_s must be a number"),
        ("world: [depot]\n", "world must be a name"),
        (BOMB, "anchor bomb"),
        ("topics: {odom: /odom\n", "not valid YAML"),
    ],
)
def test_a_bad_rosbag_yaml_is_every_bags_one_line_reject(
    tmp_path: Path, text: str, words: str
) -> None:
    dp = DataPaths(tmp_path / "d")
    bag = straight_run().write_rosbag2(dp.raw / "good")
    (dp.root / "rosbag.yaml").write_text(text)
    m = ingest_trace(bag, dp)
    assert m.status == "rejected" and words in m.reason and "rosbag.yaml" in m.reason, m.reason
    assert "\n" not in m.reason and len(m.reason) <= MAX_REASON


def test_sitcost_ingest_prints_reasons_not_tracebacks(
    hostile: tuple[DataPaths, dict[str, list[str]]], tmp_path: Path
) -> None:
    dp, _ = hostile
    root = tmp_path / "d"
    for name in ("good", "meta-bomb", "odom-nan", "recursive-schema"):
        src = next(p for p in dp.raw.iterdir() if p.name.split(".")[0] == name)
        dst = root / "raw" / src.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copyfile)(src, dst)
    (root / "rosbag.yaml").write_text("frames: map\n")
    cli = [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(root), "ingest"]
    run = subprocess.run([*cli, *sorted(map(str, (root / "raw").iterdir()))],
                         capture_output=True, text=True, cwd=REPO, timeout=300)  # fmt: skip
    assert "Traceback" not in run.stderr + run.stdout, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 4 and all("rejected" in ln and "frames must be" in ln for ln in lines)


def test_the_bag_config_is_in_the_ingest_key_and_folders_in_the_index(alone: DataPaths) -> None:
    assert "good" in index.read(alone)  # a rosbag2 folder is a fixed point like a file
    again = process_traces(alone, raw_files(alone.raw), Settings(), progress=False)
    assert not again
    (alone.root / "rosbag.yaml").write_text("max_gap_s: 31\n")
    try:
        ran = process_traces(alone, raw_files(alone.raw), Settings(), progress=False)
        assert [m.stage for m in ran][:1] == ["ingest"]  # a changed config ingests again
    finally:
        (alone.root / "rosbag.yaml").unlink()
        process_traces(alone, raw_files(alone.raw), Settings(), progress=False)
