"""The per-trace wiring: incremental, safe against bad files and kills, deterministic."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import duckdb
import polars as pl
import pyarrow.parquet as pq
import pytest

from pipeline.core import tables
from pipeline.core.errors import UsageError
from pipeline.core.lock import data_lock
from pipeline.core.manifest import Manifest, write_manifest
from pipeline.core.paths import REPO, DataPaths
from pipeline.formats import db
from pipeline.formats.trace import read_trace
from pipeline.model.datasets import RunSpec
from pipeline.model.world import load_world
from pipeline.stages.simulate import simulate_trace
from pipeline.wiring.run import Settings, process_traces
from tests.data import copy_raw as _copy_raw
from tests.hostile import chunk_offsets, rewrite_trace


def _outputs(dp: DataPaths) -> dict[str, bytes]:
    """Every Parquet partition of a data root, by relative path."""
    return {
        str(p.relative_to(dp.root)): p.read_bytes() for p in sorted(dp.root.rglob("part-0.parquet"))
    }


def test_second_run_does_nothing_and_new_traces_cost_only_themselves(
    small_raw: Path, tmp_path: Path
) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=3)
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    assert len(ran) == 9 and all(m.status == "ok" for m in ran)
    assert process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False) == []
    new = sorted(small_raw.glob("*.mcap"))[3]
    shutil.copy2(new, dp.raw / new.name)
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    assert {m.trace for m in ran} == {new.stem} and len(ran) == 3
    # a changed setting reruns only the stages that depend on it
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(threshold=0.7), progress=False)
    assert {m.stage for m in ran} == {"viterbi", "traversals"} and len(ran) == 8


def test_bad_files_are_set_aside_and_the_rest_goes_on(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=2)
    data = sorted(small_raw.glob("*.mcap"))[2].read_bytes()
    (dp.raw / "cut.mcap").write_bytes(data[: len(data) // 10])
    (dp.raw / "notes.mcap").write_text("not a log\n")
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), jobs=2, progress=False)
    status = {(m.trace, m.stage): m.status for m in ran}
    assert status[("cut", "ingest")] == "rejected" and status[("notes", "ingest")] == "rejected"
    good = [f.stem for f in sorted(small_raw.glob("*.mcap"))[:2]]
    assert all(status[(t, "traversals")] == "ok" for t in good)
    got = duckdb.execute(
        "select trace, stage, reason from read_parquet($g, hive_partitioning = true) "
        "order by trace",
        {"g": str(dp.rejects / "trace=*" / "part-0.parquet")},
    ).fetchall()
    assert [(t, s) for t, s, _ in got] == [("cut", "ingest"), ("notes", "ingest")]
    assert all(f"{t}.mcap" in r for t, _, r in got)
    # rejected traces are not retried by the next run
    assert process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False) == []


def test_same_inputs_give_identical_outputs(small_raw: Path, tmp_path: Path) -> None:
    a = _copy_raw(small_raw, tmp_path / "a", n=3)
    b = _copy_raw(small_raw, tmp_path / "b", n=3)
    process_traces(a, sorted(a.raw.glob("*.mcap")), Settings(), jobs=1, progress=False)
    process_traces(b, sorted(b.raw.glob("*.mcap")), Settings(), jobs=2, progress=False)
    out_a, out_b = _outputs(a), _outputs(b)
    assert out_a.keys() == out_b.keys() and len(out_a) == 3 * 7
    assert out_a == out_b


def test_killed_run_leaves_only_whole_files_and_resumes(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d")
    traces = {f.stem for f in dp.raw.glob("*.mcap")}
    cmd = [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(dp.root), "process"]
    proc = subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    proc.stderr.readline()  # the first trace is done: kill it in the middle of the rest
    time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # strict: the kill landed before the run finished, not after
    assert proc.returncode == -signal.SIGKILL
    done = {p.parent.name.removeprefix("trace=") for p in dp.events.glob("trace=*/part-0.parquet")}
    assert 1 <= len(done) < len(traces)
    for f in dp.root.rglob("part-0.parquet"):
        pq.read_table(f)  # every visible partition is whole
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
    assert {p.name.removeprefix("trace=") for p in dp.events.glob("trace=*")} == traces
    for t in traces:
        tables.read_partition("events", dp.events, t)
    fresh = _copy_raw(small_raw, tmp_path / "fresh")
    process_traces(fresh, sorted(fresh.raw.glob("*.mcap")), Settings(), progress=False)
    assert _outputs(dp) == _outputs(fresh)  # resumed = never interrupted, byte for byte


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_process_is_incremental(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=2)
    installed = REPO / ".venv" / ".installed"
    make = ["make", "--no-print-directory", "-o", str(installed), f"DATA={dp.root}", "process"]
    if not installed.exists():
        pytest.skip("the venv is not installed by make")
    first = subprocess.run(make, cwd=REPO, capture_output=True, text=True, check=True)
    assert "sitcost" in first.stdout
    second = subprocess.run(make, cwd=REPO, capture_output=True, text=True, check=True)
    assert "Nothing to be done" in second.stdout or "is up to date" in second.stdout
    new = sorted(small_raw.glob("*.mcap"))[2]
    shutil.copy2(new, dp.raw / new.name)
    third = subprocess.run(make, cwd=REPO, capture_output=True, text=True, check=True)
    # copied with its old mtime, the new trace is still noticed; only its stages run
    assert f"{new.stem}: ingest:ok viterbi:ok traversals:ok" in third.stderr
    assert third.stderr.count("ingest:ok") == 1


HOSTILE = {
    "equals": "site=lobby",  # old: "Hive partition mismatch" for the whole dataset
    "newline": "two\nlines",  # old: the same
    "backslash": "back\\slash",  # old: the trace vanished from every view
    "percent": "run%2F7",  # old: came back as run/7, matching no manifest
    "long": "a" + "x" * 249,  # old: ENAMETOOLONG, and every trace after it never processed
}


def _hostile_dataset(small_raw: Path, root: Path, stem: str) -> DataPaths:
    dp = DataPaths(root)
    dp.raw.mkdir(parents=True)
    shutil.copy2(small_raw / "default-0000.mcap", dp.raw / f"{stem}.mcap")
    shutil.copy2(small_raw / "default-0001.mcap", dp.raw / "zz-last.mcap")
    return dp


@pytest.mark.parametrize("stem", HOSTILE.values(), ids=HOSTILE.keys())
def test_a_hostile_file_name_is_a_safe_partition_in_every_view(
    small_raw: Path, tmp_path: Path, stem: str
) -> None:
    from pipeline.interfaces.sql_shell import open_readonly
    from pipeline.model.settings import TrainingSettings
    from pipeline.stages.ingest import trace_id
    from pipeline.wiring.shells import train_stage

    dp = _hostile_dataset(small_raw, tmp_path / "d", stem)
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    ids = {stem: trace_id(Path(stem)), "zz-last": "zz-last"}
    assert {(m.trace, m.stage): m.status for m in ran} == {
        (t, s): "ok" for t in ids.values() for s in ("ingest", "viterbi", "traversals")
    }
    con = open_readonly(dp)  # what `sitcost sql` opens
    files = dict(con.sql("select file, trace from traces").fetchall())
    assert files == {f"raw/{s}.mcap": t for s, t in ids.items()}
    events = dict(con.sql("select trace, count(*) from events group by trace").fetchall())
    assert set(events) == set(ids.values()) and min(events.values()) > 0
    for layer in ("staging", "compacted"):
        got = db.connect(dp, layer).sql("select distinct trace from steps order by 1").fetchall()
        assert got == sorted((t,) for t in ids.values())
    assert train_stage(dp, TrainingSettings(min_events=2, folds=2)).arcs_with_trees > 0


def test_a_hostile_name_rejected_alone_does_not_stop_training(
    small_raw: Path, tmp_path: Path
) -> None:
    from pipeline.model.settings import TrainingSettings
    from pipeline.stages.ingest import trace_id
    from pipeline.wiring.shells import train_stage

    dp = _hostile_dataset(small_raw, tmp_path / "d", "fine")
    (dp.raw / "bad\\name.mcap").write_text("not a log\n")  # the only entry of rejects
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    bad = trace_id(Path("bad\\name"))
    assert {(m.trace, m.stage): m.status for m in ran}[(bad, "ingest")] == "rejected"
    got = db.connect(dp).sql("select file, trace, stage from rejects").fetchall()
    assert got == [("raw/bad\\name.mcap", bad, "ingest")]
    assert (
        train_stage(dp, TrainingSettings(min_events=2, folds=2)).arcs_with_trees > 0
    )  # old: DuckDB traceback


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_treats_raw_file_names_as_data(small_raw: Path, tmp_path: Path) -> None:
    # names make or a shell would parse: a recipe after ';', a word split at the space, a variable
    dp = _copy_raw(small_raw, tmp_path / "d", n=1)
    src = sorted(small_raw.glob("*.mcap"))[1]
    hostile = [";touch PWNED;#.mcap", "a b.mcap", "$(shell touch PWNED2).mcap"]
    for name in hostile:
        shutil.copy2(src, dp.raw / name)
    installed = REPO / ".venv" / ".installed"
    if not installed.exists():
        pytest.skip("the venv is not installed by make")
    work = tmp_path / "cwd"  # make's commands run here: an injected `touch` would land here
    work.mkdir()
    make = [
        "make",
        "--no-print-directory",
        "-f",
        str(REPO / "Makefile"),
        f"VENV={REPO / '.venv'}",
        "-o",
        str(installed),
        f"DATA={dp.root}",
        "process",
    ]
    got = subprocess.run(make, cwd=work, capture_output=True, text=True)
    assert got.returncode == 0, got.stderr
    assert not list(work.iterdir()) and not (REPO / "PWNED").exists()
    from pipeline.stages.ingest import trace_id

    for name in hostile:  # progress names the trace by its safe id
        assert f"{trace_id(Path(name))}: ingest:ok" in got.stderr


# ------------------------------------------------------------------ hostile inputs (issue #11)
def _sitcost(root: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(root), *args]


def test_two_runs_on_one_data_root_lose_nothing(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d")
    cmd = _sitcost(dp.root, "process")
    # this test holds the root first, so both runs are sure to meet: both wait for it, then one
    # runs while the other goes on waiting, then finds everything done
    with data_lock(dp.root, "the test"):
        procs = [
            subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE, text=True) for _ in range(2)
        ]
        first_lines = []
        for p in procs:
            assert p.stderr is not None
            first_lines.append(p.stderr.readline())
    assert all("is in use by the test (pid" in line for line in first_lines), first_lines
    errs = [
        line + p.communicate(timeout=300)[1] for line, p in zip(first_lines, procs, strict=True)
    ]
    assert [p.returncode for p in procs] == [0, 0], errs
    worked = [e for e in errs if "ingest:ok" in e]
    assert len(worked) == 1, errs  # the other found every trace up to date
    assert not dp.rejects.exists() or not list(dp.rejects.glob("trace=*/part-0.parquet"))
    fresh = _copy_raw(small_raw, tmp_path / "fresh")
    process_traces(fresh, sorted(fresh.raw.glob("*.mcap")), Settings(), progress=False)
    assert _outputs(dp) == _outputs(fresh)


def test_a_malformed_message_does_not_stop_the_run(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=2)
    src = sorted(small_raw.glob("*.mcap"))[2]

    def route_int(topic: str, i: int, msg: dict[str, Any]) -> object:
        return msg | {"route": 7} if topic == "/nav/situation" and i == 3 else msg

    rewrite_trace(src, dp.raw / "bad.mcap", message=route_int)
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), jobs=2, progress=False)
    status = {(m.trace, m.stage): m.status for m in ran}
    assert status[("bad", "ingest")] == "rejected"
    assert sum(v == "ok" and s == "traversals" for (_, s), v in status.items()) == 2
    reason = tables.read_partition("rejects", dp.rejects, "bad")["reason"][0]
    assert (
        reason
        == "raw/bad.mcap: /nav/situation: message 3: field route has type integer, expected array"
    )


def _other_world(text: str) -> str:
    """The world's text with a different description: another world hash, same arcs."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("description:"))
    lines[i] = "description: not the lobby you know"
    return "\n".join(lines) + "\n"


def test_a_trace_cannot_poison_another_world(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=2)
    src = sorted(small_raw.glob("*.mcap"))[2]
    real = read_trace(src)
    assert real.world_text is not None
    # sorted first: under the old code its text was stored under the claimed (real) hash
    rewrite_trace(src, dp.raw / "aaa-poison.mcap", world_text=_other_world(real.world_text))
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    status = {(m.trace, m.stage): m.status for m in ran}
    good = [f.stem for f in sorted(small_raw.glob("*.mcap"))[:2]]
    assert all(status[(t, "traversals")] == "ok" for t in good), ran
    stored = (dp.worlds / f"{real.meta.world_hash}.yaml").read_text()
    assert stored == real.world_text
    row = tables.read_partition("traces", dp.traces, "aaa-poison").row(0, named=True)
    assert row["world_hash"] != real.meta.world_hash  # its own world, under its own hash
    assert status[("aaa-poison", "viterbi")] == "rejected"  # its model hash no longer matches


def test_rejections_are_retried_once_their_cause_is_gone(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=2)
    files = sorted(dp.raw.glob("*.mcap"))
    process_traces(dp, files, Settings(), progress=False)
    real = read_trace(files[0])
    assert real.world_text is not None
    want = _outputs(dp)
    # a data root as the old code left it: the store poisoned, the good traces rejected by
    # viterbi as "up to date", their events gone
    world = dp.worlds / f"{real.meta.world_hash}.yaml"
    world.write_text(_other_world(real.world_text))
    for f in files:
        write_manifest(dp, Manifest("viterbi", f.stem, "rejected", "model hash differs", key="old"))
        dp.manifest("traversals", f.stem).unlink()
        tables.remove_partition(dp.viterbi, f.stem)
        tables.remove_partition(dp.events, f.stem)
    ran = process_traces(dp, files, Settings(), progress=False)
    assert all(m.status == "ok" for m in ran) and len(ran) >= 4
    assert world.read_text() == real.world_text and _outputs(dp) == want
    # an altered store is noticed on its own, and restored from the trace
    world.write_text(_other_world(real.world_text))
    process_traces(dp, files, Settings(), progress=False)
    assert world.read_text() == real.world_text and _outputs(dp) == want
    # an input that vanished is not a verdict either: a removed partition is rebuilt
    tables.remove_partition(dp.steps, files[1].stem)
    ran = process_traces(dp, files, Settings(), progress=False)
    assert {m.trace for m in ran} == {files[1].stem} and _outputs(dp) == want


def test_a_missing_world_is_retried_once_another_trace_brings_it(
    small_raw: Path, tmp_path: Path
) -> None:
    dp = DataPaths(tmp_path / "d")
    src = sorted(small_raw.glob("*.mcap"))
    bare = rewrite_trace(src[0], tmp_path / "bare.mcap", world_text=None)
    ran = process_traces(dp, [bare], Settings(), progress=False)
    assert [(m.stage, m.status) for m in ran] == [("ingest", "ok"), ("viterbi", "rejected")]
    assert "not attached or stored" in ran[1].reason
    ran = process_traces(dp, [bare, src[1]], Settings(), progress=False)
    assert {(m.trace, m.stage, m.status) for m in ran if m.trace == "bare"} == {
        ("bare", "viterbi", "ok"),
        ("bare", "traversals", "ok"),
    }


def test_the_tables_follow_raw(small_raw: Path, tmp_path: Path) -> None:
    dp = _copy_raw(small_raw, tmp_path / "d", n=3)
    (dp.raw / "notes.mcap").write_text("not a log\n")
    process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    gone = sorted(dp.raw.glob("default-*.mcap"))[0]
    gone.unlink()
    (dp.raw / "notes.mcap").unlink()
    process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    con = db.connect(dp)
    for table in ("traces", "steps", "beliefs", "truth", "viterbi", "events", "rejects"):
        got = con.execute(f"select distinct trace from {table} order by trace").fetchall()
        assert gone.stem not in {t for (t,) in got} and "notes" not in {t for (t,) in got}
    assert not list(dp.manifests.glob(f"*/{gone.stem}.json"))


def test_two_files_with_one_trace_id_are_refused(small_raw: Path, tmp_path: Path) -> None:
    src = sorted(small_raw.glob("*.mcap"))
    for k, folder in enumerate(("a", "b")):
        (tmp_path / folder).mkdir()
        shutil.copy2(src[k], tmp_path / folder / "x.mcap")
    dp = DataPaths(tmp_path / "d")
    with pytest.raises(UsageError, match=r"a/x\.mcap and .*b/x\.mcap both give trace id 'x'"):
        process_traces(dp, [tmp_path / "a/x.mcap", tmp_path / "b/x.mcap"], Settings())
    got = subprocess.run(
        _sitcost(dp.root, "process", str(tmp_path / "a/x.mcap"), str(tmp_path / "b/x.mcap")),
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert (
        got.returncode == 2 and got.stderr.count("\n") == 1 and "both give trace id" in got.stderr
    )
    assert not dp.traces.exists()


def test_a_salvaged_trace_keeps_only_events_its_cut_cannot_change(
    small_raw: Path, tmp_path: Path
) -> None:
    dp = DataPaths(tmp_path / "d")
    dp.raw.mkdir(parents=True)
    src = max(small_raw.glob("*.mcap"), key=lambda p: p.stat().st_size)
    shutil.copy2(src, dp.raw / "whole.mcap")
    data = src.read_bytes()
    chunks = chunk_offsets(data)
    (dp.raw / "cut.mcap").write_bytes(data[: chunks[2 * len(chunks) // 3] + 50])
    process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    n = tables.read_partition("traces", dp.traces, "cut")["n_steps"][0]
    cut = tables.read_partition("events", dp.events, "cut")
    whole = tables.read_partition("events", dp.events, "whole")
    assert cut.height > 0 and cut["event"].to_list() == list(range(cut.height))
    tail = Settings().partial_tail
    assert cut["exit_step"].max() < n - tail
    key = ["kind", "arc", "entry_step", "exit_step"]
    assert cut.select(key).join(whole.select(key), on=key, how="anti").height == 0
    # the whole trace has events in that tail: they were dropped, not absent
    assert whole.filter((pl.col("exit_step") >= n - tail) & (pl.col("exit_step") < n)).height > 0


def test_later_stages_name_the_file_in_their_reasons(small_raw: Path, tmp_path: Path) -> None:
    dp = DataPaths(tmp_path / "d")
    dp.raw.mkdir(parents=True)

    def far_state(topic: str, i: int, msg: dict[str, Any]) -> object:
        return (
            msg | {"states": [10**6], "probs": [1.0]} if topic == "/nav/belief" and i == 5 else msg
        )

    rewrite_trace(sorted(small_raw.glob("*.mcap"))[0], dp.raw / "far.mcap", message=far_state)
    ran = process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
    assert [(m.stage, m.status) for m in ran] == [("ingest", "ok"), ("viterbi", "rejected")]
    reason = tables.read_partition("rejects", dp.rejects, "far")["reason"][0]
    assert reason.startswith("raw/far.mcap: belief state out of range"), reason


# --------------------------------------------------------------------- time zones and DST
LOBBY_SEED = 2  # stops O4 -> O1 -> O4: both legs cross the lobby on the shortest route (simulate)


def test_lunch_stays_at_local_noon_across_a_dst_change(scratch: DataPaths) -> None:
    """wean-lobby is in America/New_York, where clocks went forward on Sunday 10 March 2024:
    noon on the Friday before is 17:00 UTC, noon on the Monday after is 16:00 UTC. Both runs
    meet the lunch crowd, and ingest and traversals give both the same local noon."""
    zone = load_world("wean-lobby").timezone
    assert zone == "America/New_York"
    runs = {
        "fri": RunSpec("dst-fri", "t", "wean-lobby", LOBBY_SEED, datetime(2024, 3, 8, 12, 0)),
        "mon": RunSpec("dst-mon", "t", "wean-lobby", LOBBY_SEED, datetime(2024, 3, 11, 12, 0)),
        "mon_early": RunSpec(
            "dst-mon-early", "t", "wean-lobby", LOBBY_SEED, datetime(2024, 3, 11, 9, 0)
        ),
    }
    files = {k: simulate_trace(r, scratch.raw) for k, r in runs.items()}
    utc_hour = {"fri": 17, "mon": 16, "mon_early": 13}
    for k, f in files.items():
        meta = read_trace(f).meta
        assert meta.timezone == zone
        start = datetime.fromtimestamp(meta.start_ns / 1e9, tz=UTC)
        assert (start.hour, start.minute) == (utc_hour[k], 0), k  # true UTC in the log
    process_traces(scratch, sorted(files.values()), Settings(), jobs=1, progress=False)
    for k, day in (("fri", 5), ("mon", 1), ("mon_early", 1)):
        trace = runs[k].trace
        steps = tables.read_partition("steps", scratch.steps, trace)
        hour = 9 if k == "mon_early" else 12
        assert steps["time_of_day_s"][0] == hour * 3600 and steps["day_of_week"][0] == day
        truth = tables.read_partition("truth", scratch.truth, trace)
        # the schedule (weekdays 11:30-13:30 local, lobby x4; random obstacles <= 2.5, never in
        # the lobby) is on local hours on both sides of the change
        crowded = float(truth["slowdown"].max())  # type: ignore[arg-type]
        assert (crowded == 4.0) == (k != "mon_early"), k
        events = tables.read_partition("events", scratch.events, trace)
        assert (events["day_of_week"] == day).all() and (events["date"] == runs[k].start.day).all()
        assert events["ct_s"].min() >= hour * 3600  # type: ignore[operator]
        assert events["ct_s"].max() < (hour + 1) * 3600  # type: ignore[operator]
        lobby = events.filter(pl.col("arc").is_in([12, 13]) & (pl.col("kind") == "traversal"))
        assert lobby.height > 0
        if k != "mon_early":
            assert lobby["weight"].min() > 2.0  # type: ignore[operator]


# --- an imported site: the depot world made from its nav2_route graph -------------------------


def test_a_run_on_the_imported_depot_world_goes_through_process(tmp_path: Path) -> None:
    from datetime import datetime

    from pipeline.model.datasets import RunSpec
    from pipeline.stages.simulate import route_nodes, simulate_run, write_trace

    dp = DataPaths(tmp_path / "depot")
    run = RunSpec("depot-0000", "test", "depot", seed=5, start=datetime(2024, 3, 4, 9, 0))
    sim = simulate_run(run)
    assert sim.meta.extra["outcome"] == "all legs reached"
    path = write_trace(sim, dp.raw)
    ran = process_traces(dp, [path], Settings(), progress=False)
    assert [m.status for m in ran] == ["ok", "ok", "ok"]
    events = tables.read_partition("events", dp.events, "depot-0000")
    traversed = set(events.filter(events["kind"] == "traversal")["arc"].to_list())
    m = sim.model
    routes: set[int] = set()
    for leg in {st.leg.index: st.leg for st in sim.steps}.values():
        route_nodes(m.world, leg.nodes[0], leg.goal, leg.route)  # a path start -> goal
        routes |= set(leg.route)
    cells = m.state_cell[[st.true_state for st in sim.steps]]
    driven = {int(a) for a in m.cell_arc[cells] if a >= 0}  # arcs the robot truly was inside
    # the traversals found are on arcs the robot drove, and cover most of its routes
    assert traversed and traversed <= driven | routes
    assert len(traversed & routes) >= 0.8 * len(routes)
