"""``sitcost process --data s3://...`` against the real test S3 server: the same Parquet as a
local run, a second run that does nothing, kill -9 and rerun, two runs at once, a corrupt raw
object set aside, and a data root copied from a disk to a bucket (up to date there)."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import orjson
import pytest

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats.versions import current_file
from pipeline.interfaces.cli import main
from pipeline.wiring.run import Settings, process_traces, raw_files
from tests.s3server import environ_with

# what a local run leaves that is no output (locks, the empty dirty folder)
_NOT_OUTPUT = (".lock", "compact/.lock")


@pytest.fixture(scope="module")
def local_run(small_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The six traces processed on a local root of this module's own (the session's
    small_dataset is shared: other tests add to it)."""
    dp = DataPaths(tmp_path_factory.mktemp("local") / "root")
    shutil.copytree(small_raw, dp.raw)
    process_traces(dp, raw_files(dp.raw), Settings(), progress=False)
    return dp


def _upload_raw(store: Store, raw: Path) -> None:
    for f in sorted(raw.glob("*.mcap")):
        store.put(f, f"raw/{f.name}")


def _local_outputs(root: Path, suffix: str) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob(f"*{suffix}")):
        name = p.relative_to(root).as_posix()
        if p.is_file() and not name.startswith("raw/") and name not in _NOT_OUTPUT:
            out[name] = p.read_bytes()
    return out


def _store_outputs(store: Store, suffix: str) -> dict[str, bytes]:
    return {
        n: store.read_bytes(n)
        for n in store.list()
        if n.endswith(suffix) and not n.startswith("raw/")
    }


def _manifests_but_keys(docs: dict[str, bytes]) -> dict[str, dict[str, object]]:
    out = {}
    for n, data in docs.items():
        if n.startswith("manifests/") and n.endswith(".json"):
            d = orjson.loads(data)
            d.pop("key")
            out[n] = d
    return out


def assert_same_as_local(store: Store, dp: DataPaths, current: bytes | None = None) -> None:
    """Every Parquet object (staging, compacted, but the processed index, whose keys and stats
    say where it is) and every compacted-layer JSON is byte-identical to the local run's
    (``current``: the version pointer expected, when not the local one); the
    manifests are the same but for their raw keys; the worlds are the same bytes."""
    index = "manifests/processed.parquet"
    local = {n: b for n, b in _local_outputs(dp.root, ".parquet").items() if n != index}
    remote = {n: b for n, b in _store_outputs(store, ".parquet").items() if n != index}
    assert sorted(remote) == sorted(local)
    assert [n for n in local if remote[n] != local[n]] == []
    for suffix in (".yaml",):
        assert _store_outputs(store, suffix) == _local_outputs(dp.root, suffix)
    lj, rj = _local_outputs(dp.root, ".json"), _store_outputs(store, ".json")
    assert {n: b for n, b in rj.items() if n.startswith("compact/")} == {
        n: b for n, b in lj.items() if n.startswith("compact/")
    } | ({"compact/current.json": current} if current is not None else {})
    assert _manifests_but_keys(rj) == _manifests_but_keys(lj)
    assert not [n for n in store.list("compact/dirty/")]  # every change folded in


def _sitcost(url: str, env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "pipeline.interfaces.cli", "--data", url, *args],
        env=environ_with(env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_process_on_a_bucket_gives_the_local_bytes_and_a_rerun_does_nothing(
    s3_root: str, local_run: DataPaths, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store(s3_root)
    _upload_raw(store, local_run.raw)
    assert main(["--data", s3_root, "process", "--jobs", "2"]) == 0
    assert_same_as_local(store, local_run)
    capsys.readouterr()
    before = store.list()
    assert main(["--data", s3_root, "process"]) == 0
    err = capsys.readouterr().err
    assert "6 traces up to date (processed index), 0 to check" in err
    assert "0 stage runs" in err
    assert store.list() == before  # not one object written, not even the index
    assert main(["--data", s3_root, "compact"]) == 0
    assert '"version": null' in capsys.readouterr().out
    # a partition altered or removed by something else: its trace's stages run again
    events = "events/trace=default-0001/part-0.parquet"
    store.write_bytes(events, b"not parquet")
    store.delete("steps/trace=default-0002/part-0.parquet")
    assert main(["--data", s3_root, "process"]) == 0
    err = capsys.readouterr().err
    assert "4 traces up to date (processed index), 2 to check" in err
    assert "default-0001: ingest:ok viterbi:ok traversals:ok" in err
    version = orjson.loads(current_file(local_run).read_bytes())
    again = orjson.dumps(
        {**version, "version": 2}, option=orjson.OPT_INDENT_2 | orjson.OPT_SORT_KEYS
    )
    assert_same_as_local(store, local_run, again)  # the same segments, a new version


def test_kill_9_in_the_middle_then_rerun(
    s3_root: str, s3_env: dict[str, str], local_run: DataPaths
) -> None:
    store = Store(s3_root)
    _upload_raw(store, local_run.raw)
    env = {**s3_env, "SITCOST_LEASE_SECONDS": "2"}
    run = _sitcost(s3_root, env, "process")
    deadline = time.monotonic() + 240
    while not store.list("manifests/traversals/") and run.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    run.send_signal(signal.SIGKILL)
    run.communicate()
    done = len(store.list("manifests/traversals/"))
    assert done < 6, "the run finished before it was killed"
    assert not store.exists("compact/current.json")
    again = _sitcost(s3_root, env, "process")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert_same_as_local(store, local_run)


def test_two_runs_at_once_lose_no_trace(
    s3_root: str, s3_env: dict[str, str], local_run: DataPaths
) -> None:
    store = Store(s3_root)
    _upload_raw(store, local_run.raw)
    runs = [_sitcost(s3_root, s3_env, "process") for _ in range(2)]
    errs = [r.communicate(timeout=300)[1] for r in runs]
    assert [r.returncode for r in runs] == [0, 0], errs
    assert any("is in use by sitcost process (pid" in e for e in errs)
    assert_same_as_local(store, local_run)


def test_a_corrupt_raw_object_is_set_aside(
    s3_root: str, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store(s3_root)
    store.write_bytes("raw/bad.mcap", b"\x89MCAP0\r\n" + b"\xff" * 200)
    store.write_bytes("raw/notes.txt", b"not an input")
    assert main(["--data", s3_root, "process"]) == 0
    m = orjson.loads(store.read_bytes("manifests/ingest/bad.json"))
    assert m["status"] == "rejected"
    assert "raw/bad.mcap" in m["reason"] and "\n" not in m["reason"]
    assert store.exists("rejects/trace=bad/part-0.parquet")
    assert "ingest rejected: raw/bad.mcap" in capsys.readouterr().err
    assert s3_root not in m["reason"] and "/tmp" not in m["reason"]
    # the bad object replaced by a good one is taken up; removed, its tables go
    store.delete("raw/bad.mcap")
    assert main(["--data", s3_root, "process"]) == 0
    assert not [n for n in store.list() if "bad" in n]


def test_a_root_copied_from_disk_to_a_bucket_is_up_to_date(
    s3_root: str, local_run: DataPaths, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Copied with ``root copy``, no trace's stages run on the bucket: each ingest manifest's
    MD5 is its raw object's ETag, so the manifests get the bucket's raw key (a few PUTs) and
    nothing else is written; sql and train answer as on the disk. Copied on to another
    bucket prefix (server-side copies keep the ETags), the root is up to date there too."""
    store = Store(s3_root)
    assert main(["root", "copy", str(local_run.root), s3_root]) == 0
    capsys.readouterr()
    before = store.list()
    assert main(["--data", s3_root, "process"]) == 0
    err = capsys.readouterr().err
    assert "6 traces copied from another storage" in err
    assert "0 stage runs" in err and "[1/" not in err
    after = store.list()
    changed = sorted(n for n in after if before.get(n) != after[n])
    assert sorted(after) == sorted(before)
    ingest = [f"manifests/ingest/{t}.json" for t in ("default-0001", "default-0002")]
    assert set(ingest) <= set(changed)
    assert all(n.startswith("manifests/") and n.endswith((".json", ".parquet")) for n in changed)
    assert_same_as_local(store, local_run)
    m = orjson.loads(store.read_bytes(ingest[0]))
    raw = store.stat("raw/default-0001.mcap")
    assert raw is not None and m["key"].startswith("etag:") and m["digest"] == raw.tag
    assert main(["--data", s3_root, "process"]) == 0
    assert "6 traces up to date (processed index), 0 to check" in capsys.readouterr().err
    assert store.list() == after
    query = (
        "select trace, arc, count(*) as n, sum(weight) as w from events group by all order by all"
    )
    assert main(["--data", s3_root, "sql", query]) == 0
    there = capsys.readouterr().out
    assert main(["--data", str(local_run.root), "sql", query]) == 0
    assert capsys.readouterr().out == there
    local = tmp_path / "copy"
    shutil.copytree(local_run.root, local)
    assert main(["--data", str(local), "train"]) == 0
    trained = capsys.readouterr().out
    assert main(["--data", s3_root, "train"]) == 0
    assert capsys.readouterr().out == trained
    assert store.read_bytes("models/costs.parquet") == (local / "models/costs.parquet").read_bytes()
    twin = s3_root + "-twin"
    assert main(["root", "copy", s3_root, twin]) == 0
    assert main(["--data", twin, "process"]) == 0
    err = capsys.readouterr().err
    assert "6 traces up to date (processed index), 0 to check" in err and "0 stage runs" in err


def test_commands_without_object_storage_refuse_in_one_line(
    s3_root: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--data", s3_root, "ingest", "x.mcap"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sitcost ingest: takes a local data root" in err
    assert main(["--data", s3_root, "process", "raw/x.mcap"]) == 2
    assert "give no FILES" in capsys.readouterr().err
