"""The pipeline on a real Dask cluster (scheduler + two worker processes) against one machine."""

from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cloudpickle
import dask
import polars as pl
import pytest
from distributed import Client, LocalCluster
from distributed.diagnostics.plugin import WorkerPlugin

from pipeline.core import tables
from pipeline.core.errors import ClusterError
from pipeline.core.manifest import Manifest, read_manifest
from pipeline.core.paths import DataPaths
from pipeline.core.store import Stat, Store
from pipeline.wiring import cluster, index, remote, run
from pipeline.wiring.run import STAGES, Settings, process_traces
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le

# Workers unpickle the kill plugin by value: this module is not importable in their processes.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def address() -> Iterator[str]:
    """A scheduler and two single-threaded worker processes (with nannies that restart them)."""
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,  # type: ignore[no-untyped-call]
        dashboard_address=None,
    ) as lc:
        yield lc.scheduler_address


def output_files(root: Path) -> dict[str, bytes]:
    """Every file under a data root by relative path, temporary files and the processed index
    (paths and inodes of this root's files) left out."""
    skip = index.index_file(DataPaths(root))
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp") and p != skip
    }


def single_machine(root: Path, files: list[Path]) -> tuple[DataPaths, list[Manifest]]:
    dp = DataPaths(root)
    return dp, process_traces(dp, files, Settings(), jobs=1, progress=False)


def test_cluster_run_writes_the_same_bytes(
    small_raw: Path, tmp_path: Path, address: str, capsys: pytest.CaptureFixture[str]
) -> None:
    files = sorted(small_raw.glob("*.mcap"))
    one, ran_one = single_machine(tmp_path / "one", files)
    dp = DataPaths(tmp_path / "cluster")
    ran = cluster.process_traces_on_cluster(dp, files, Settings(), address)
    want = output_files(one.root)
    assert {k.split("/")[0] for k in want} >= {
        "steps",
        "beliefs",
        "viterbi",
        "events",
        "manifests",
        "traces",
        "compact",  # the compaction's segments, written by the workers: the same bytes
    }
    assert output_files(dp.root) == want
    assert ran == ran_one
    # the workers' index rows: every trace, up to date on the next run
    rows = {t: (r.raw, r.raw_key, r.settings) for t, r in index.read(dp).items()}
    assert rows == {t: (r.raw, r.raw_key, r.settings) for t, r in index.read(one).items()}
    assert sorted(rows) == [f.stem for f in files]
    assert run.check_index(dp, files, Settings())[1] == []
    err = capsys.readouterr().err
    assert f"dask: {address}, 2 workers, {len(files)} traces" in err
    assert f"[{len(files)}/{len(files)}]" in err
    # A second run finds everything up to date and rewrites nothing.
    again = cluster.process_traces_on_cluster(dp, files, Settings(), address, progress=False)
    assert again == []
    assert output_files(dp.root) == want


class KillOnIngest(WorkerPlugin):
    """Kills its worker process while the chosen trace's task runs: after ingest, before the
    Viterbi stage is done. With a marker file it happens once (so the rerun can succeed),
    without one every time. Each kill appends the worker's pid to ``log``."""

    name = "kill-on-ingest"

    def __init__(self, dp: DataPaths, trace: str, log: Path, once: bool = True) -> None:
        self.dp, self.trace, self.log, self.once = dp, trace, log, once

    def transition(self, key: Any, start: str, finish: str, **kwargs: Any) -> None:
        if (
            finish == "executing"
            and str(key).startswith(f"sitcost-process-{self.trace}-")
            and not (self.once and self.log.exists())
        ):
            with self.log.open("a") as f:
                f.write(f"{os.getpid()}\n")
            threading.Thread(target=self._kill_after_ingest, daemon=True).start()

    def _kill_after_ingest(self) -> None:
        while (m := read_manifest(self.dp, "ingest", self.trace)) is None or not m.key:
            time.sleep(0.002)  # ingest_trace writes it keyless first, process_trace adds the key
        os._exit(1)


def test_worker_killed_mid_task_loses_nothing(
    small_raw: Path, tmp_path: Path, address: str
) -> None:
    files = sorted(small_raw.glob("*.mcap"))
    one, ran_one = single_machine(tmp_path / "one", files)
    dp = DataPaths(tmp_path / "cluster")
    victim = files[2].stem
    marker = tmp_path / "killed"
    with Client(address) as client:  # type: ignore[no-untyped-call]
        client.register_plugin(KillOnIngest(dp, victim, marker, once=True))
        try:
            ran = cluster.process_traces_on_cluster(dp, files, Settings(), address, progress=False)
        finally:
            client.unregister_worker_plugin(KillOnIngest.name)
        client.wait_for_workers(2, timeout=120)  # the nanny restarted the dead one
    assert marker.exists()
    assert output_files(dp.root) == output_files(one.root)
    # The rerun found the dead worker's ingest done and redid only what was left.
    redone = [m.stage for m in ran if m.trace == victim]
    assert redone == ["viterbi", "traversals"]
    for f in files:  # every trace: what the last attempt ran is a tail of the full run
        got = [m for m in ran if m.trace == f.stem]
        full = [m for m in ran_one if m.trace == f.stem]
        assert got == full[len(full) - len(got) :]


def test_trace_that_kills_every_worker_is_set_aside(
    small_raw: Path, tmp_path: Path, address: str
) -> None:
    files = sorted(small_raw.glob("*.mcap"))[:2]
    dp = DataPaths(tmp_path / "cluster")
    victim = files[0]
    kills = tmp_path / "kills"
    with Client(address) as client:  # type: ignore[no-untyped-call]
        client.register_plugin(KillOnIngest(dp, victim.stem, kills, once=False))
        try:
            ran = cluster.process_traces_on_cluster(dp, files, Settings(), address, progress=False)
        finally:
            client.unregister_worker_plugin(KillOnIngest.name)
        client.wait_for_workers(2, timeout=120)
    allowed = dask.config.get("distributed.scheduler.allowed-failures")
    assert len(kills.read_text().split()) == allowed + 1
    [aside] = [m for m in ran if m.trace == victim.stem]
    assert (aside.stage, aside.status) == ("process", "rejected")
    assert str(victim) in aside.reason and "died" in aside.reason
    # The other trace is done, on disk (its result may have been lost with a worker and redone).
    assert all(m.status == "ok" for m in ran if m.trace == files[1].stem)
    assert [read_manifest(dp, s, files[1].stem) is not None for s in STAGES] == [True] * 3


def bad_raw(small_raw: Path, folder: Path) -> list[Path]:
    """Three good traces, one truncated to a third and one that is not MCAP at all."""
    folder.mkdir()
    good = sorted(small_raw.glob("*.mcap"))[:3]
    for f in good:
        shutil.copy2(f, folder / f.name)
    data = good[0].read_bytes()
    (folder / "cut-0000.mcap").write_bytes(data[: len(data) // 3])
    (folder / "junk-0000.mcap").write_bytes(b"PAR1 this is not an MCAP file\n" * 40)
    return sorted(folder.glob("*.mcap"))


def test_bad_input_is_set_aside_as_on_one_machine(
    small_raw: Path, tmp_path: Path, address: str
) -> None:
    files = bad_raw(small_raw, tmp_path / "raw")
    one, ran_one = single_machine(tmp_path / "one", files)
    dp = DataPaths(tmp_path / "cluster")
    ran = cluster.process_traces_on_cluster(dp, files, Settings(), address, progress=False)
    assert output_files(dp.root) == output_files(one.root)
    assert ran == ran_one
    status = {(m.trace, m.stage): m.status for m in ran}
    assert status[("junk-0000", "ingest")] == "rejected"
    assert status[("cut-0000", "ingest")] in ("partial", "rejected")
    rejects = pl.concat(
        [tables.read_partition("rejects", dp.rejects, t) for t in ("cut-0000", "junk-0000")]
    )
    by_name = {f.stem: str(f) for f in files}
    assert rejects["file"].to_list() == [by_name["cut-0000"], by_name["junk-0000"]]
    assert all("mcap" in r.lower() or "salvaged" in r for r in rejects["reason"])


def test_local_spec_starts_its_own_cluster(small_raw: Path, tmp_path: Path) -> None:
    files = sorted(small_raw.glob("*.mcap"))[:2]
    one, _ = single_machine(tmp_path / "one", files)
    dp = DataPaths(tmp_path / "cluster")
    cluster.process_traces_on_cluster(dp, files, Settings(), "local:1", progress=False)
    assert output_files(dp.root) == output_files(one.root)


def test_scheduler_specs() -> None:
    assert cluster.local_workers("local") == 2
    assert cluster.local_workers("local:3") == 3
    assert cluster.local_workers("tcp://10.0.0.1:8786") is None
    for bad in ("local:0", "local:x", "10.0.0.1:8786", ""):
        with pytest.raises(ClusterError, match="scheduler"):
            cluster.local_workers(bad)


def test_task_key_names_the_trace_and_follows_file_and_settings(
    small_raw: Path, tmp_path: Path
) -> None:
    f = sorted(small_raw.glob("*.mcap"))[0]
    dp = DataPaths(tmp_path)
    key = cluster.task_key(dp, f, Settings())
    assert key.startswith(f"sitcost-process-{f.stem}-")
    assert cluster.task_key(dp, f, Settings()) == key
    assert cluster.task_key(dp, f, Settings(threshold=0.7)) != key
    assert cluster.task_key(DataPaths(tmp_path / "other"), f, Settings()) != key
    copy = tmp_path / f.name
    shutil.copy(f, copy)
    os.utime(copy, ns=(1, 1))
    assert cluster.task_key(dp, copy, Settings()) != key


def test_training_on_the_cluster_writes_the_same_files(tmp_path: Path, address: str) -> None:
    a = le.write_dataset(tmp_path / "a")
    b = le.write_dataset(tmp_path / "b")
    train_stage(a)
    cluster.train_on_cluster(b, address)
    want = output_files(a.models)
    assert any(k.startswith("trees/") for k in want)
    assert output_files(b.models) == want


def test_store_tasks_carry_names_and_settings_only(small_raw: Path) -> None:
    store = Store("s3://fleet-bucket/site-a")
    sizes = {f.name: f.stat().st_size for f in sorted(small_raw.glob("*.mcap"))[:2]}
    listing = {f"raw/{n}": Stat(size, f"tag-{n}") for n, size in sizes.items()}
    listing |= {"raw/bag-1/metadata.yaml": Stat(300, "m"), "raw/bag-1/bag-1_0.mcap": Stat(9, "b")}
    listing |= {
        "worlds/abc.yaml": Stat(2000, "w"),
        "steps/trace=bag-1/part-0.parquet": Stat(5, "s"),
    }
    names = [*(f"raw/{n}" for n in sizes), "raw/bag-1"]
    work = [
        (store.url, n, Settings(), n == "raw/bag-1", remote.task_listing(listing, n)) for n in names
    ]
    tasks = cluster.store_tasks(store, work)
    assert [t.trace for t in tasks] == [*(Path(n).stem for n in sizes), "bag-1"]
    for t, w in zip(tasks, work, strict=True):
        assert t.args == w
        assert t.shown == f"s3://fleet-bucket/site-a/{w[1]}"
        assert t.key.startswith(f"sitcost-process-{t.trace}-")
        # what travels: a few hundred bytes whatever the trace's size, no path of this machine
        assert len(cloudpickle.dumps(t.args)) < 1500
        assert all(isinstance(st, Stat) for st in w[4].values())
        assert not any(str(small_raw) in str(a) or str(a).startswith(os.sep) for a in w[:4])
    # the key follows the object's ETag, the settings, force and the store
    t0 = tasks[0]
    name = names[0]
    objects = {name: listing[name]}
    key = cluster.store_task_key
    assert key(store, name, objects, Settings()) == t0.key
    assert key(store, name, {name: Stat(objects[name].size, "other")}, Settings()) != t0.key
    assert key(store, name, objects, Settings(threshold=0.7)) != t0.key
    assert key(store, name, objects, Settings(), force=True) != t0.key
    assert key(Store("s3://fleet-bucket/site-b"), name, objects, Settings()) != t0.key
