"""The pipeline on an external Dask cluster (``dask scheduler`` + two ``dask worker`` processes,
each in its own working directory) whose workers share no folder with the client."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cloudpickle
import orjson
import pytest
from distributed import Client
from distributed.diagnostics.plugin import WorkerPlugin

from pipeline.core.errors import ClusterError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.interfaces.commands.root import copy_root
from pipeline.wiring import cluster
from pipeline.wiring.run import STAGES, Settings, process_traces, raw_files
from tests.cluster_harness import ExternalCluster, clean_environ, external_cluster
from tests.s3server import environ_with
from tests.wiring.test_bucket import _upload_raw, assert_same_as_local

# Workers unpickle the kill plugin by value: this module is not importable in their processes.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def external(s3_env: dict[str, str]) -> Iterator[ExternalCluster]:
    """The cluster, its folders outside every folder of this test process (cwd, TMPDIR, pytest's
    temporary folders), removed after."""
    base = Path(tempfile.mkdtemp(prefix="sitcost-dask-", dir="/tmp"))
    try:
        env = {**clean_environ(), **s3_env}
        with external_cluster(base, environ_with(env)) as c:
            yield c
    finally:
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(scope="module")
def local_run(small_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The six traces processed by one local process on a root of this module's own (the
    session's small_dataset is shared: other tests add to it)."""
    dp = DataPaths(tmp_path_factory.mktemp("local") / "root")
    shutil.copytree(small_raw, dp.raw)
    process_traces(dp, raw_files(dp.raw), Settings(), progress=False)
    return dp


def _inside(a: str, b: str) -> bool:
    a, b = os.path.realpath(a), os.path.realpath(b)
    return a == b or a.startswith(b.rstrip("/") + "/")


def test_workers_share_no_folder_with_the_client(
    external: ExternalCluster, tmp_path_factory: pytest.TempPathFactory
) -> None:
    with Client(external.address) as client:  # type: ignore[no-untyped-call]
        cwds = sorted(client.run(os.getcwd).values())
        tmps = sorted(client.run(tempfile.gettempdir).values())
    assert cwds == sorted(str(d) for d in external.worker_dirs)
    assert tmps == sorted(str(d / "tmp") for d in external.worker_dirs)
    client_dirs = [os.getcwd(), str(tmp_path_factory.getbasetemp())]
    for theirs in cwds + tmps:
        for ours in client_dirs:
            assert not _inside(theirs, ours) and not _inside(ours, theirs), (theirs, ours)
    assert not _inside(cwds[0], cwds[1]) and not _inside(cwds[1], cwds[0])


def _data_files(folder: Path) -> list[str]:
    """Files under a worker's folder that hold data (a scratch root left behind)."""
    return [str(p) for p in folder.rglob("*") if p.is_file() and p.suffix in (".parquet", ".mcap")]


def _sitcost_from(cwd: Path, env: dict[str, str], *args: str) -> tuple[str, str]:
    """Run ``sitcost ARGS`` as a client in an empty folder of its own: (stdout, stderr)."""
    (cwd / "tmp").mkdir(parents=True)
    got = subprocess.run(
        [sys.executable, "-m", "pipeline.interfaces.cli", *args],
        cwd=cwd,
        env=environ_with({**clean_environ(), **env, "TMPDIR": str(cwd / "tmp")}),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert got.returncode == 0, got.stderr
    return got.stdout, got.stderr


# a group-by and a one-trace lookup over every table the stages write
QUERIES = (
    "select trace, count(*) as n, sum(weight) as w from events group by trace order by trace",
    "select * from events where trace = 'default-0003' order by event",
)


def test_bucket_on_the_external_cluster_gives_the_local_bytes(
    local_run: DataPaths,
    s3_root: str,
    s3_env: dict[str, str],
    external: ExternalCluster,
    tmp_path: Path,
) -> None:
    """``sitcost process --data s3://... --scheduler tcp://...`` from a folder of its own: the
    workers read and write the bucket, the objects are the local run's."""
    store = Store(s3_root)
    _upload_raw(store, local_run.raw)
    cli = ("--data", s3_root, "process", "--scheduler", external.address)
    _, err = _sitcost_from(tmp_path / "client", s3_env, *cli)
    n = len(list(local_run.raw.glob("*.mcap")))
    assert f"dask: {external.address}, 2 workers, {n} traces" in err
    assert f"{3 * n} stage runs, 0 rejected" in err
    assert_same_as_local(store, local_run)
    for d in [*external.worker_dirs, tmp_path / "client"]:  # the data is only on the bucket
        assert _data_files(d) == []
    before = store.list()
    _, err = _sitcost_from(tmp_path / "again", s3_env, *cli)
    assert f"{n} traces up to date (processed index), 0 to check" in err
    assert "0 stage runs" in err
    assert store.list() == before
    for i, q in enumerate(QUERIES):  # sitcost sql on the bucket: the local root's rows
        there, _ = _sitcost_from(tmp_path / f"sql-{i}", s3_env, "--data", s3_root, "sql", q)
        here, _ = _sitcost_from(
            tmp_path / f"sql-local-{i}", s3_env, "--data", str(local_run.root), "sql", q
        )
        assert there == here and len(there.splitlines()) > 2, q


def test_a_worker_that_cannot_read_the_store_is_refused(
    s3_root: str, external: ExternalCluster
) -> None:
    store = Store(s3_root)
    with Client(external.address) as client:  # type: ignore[no-untyped-call]
        with pytest.raises(ClusterError, match=r"cannot read s3://\S+/raw/none\.mcap: no such"):
            cluster.check_workers(client, store, ["raw/none.mcap"])
        store.write_bytes("raw/one.mcap", b"x")
        assert cluster.check_workers(client, store, ["raw/one.mcap"]) == 2


class KillMidWriteBack(WorkerPlugin):
    """Kills its worker process while the chosen trace's outputs go up: its worker's
    remote.write_many PUTs the first of the trace's partition objects, then the process exits,
    before the others and the manifests. Once: a marker object on the bucket (a conditional PUT)
    says it happened, so the rerun on another worker goes through."""

    name = "kill-mid-write-back"

    def __init__(self, url: str, trace: str) -> None:
        self.url, self.trace = url, trace

    def setup(self, worker: Any) -> None:
        from pipeline.wiring import remote

        self.real = real = vars(remote)["write_many"]  # pipeline.core.transfer's, as remote has it

        def dying(store: Store, objects: dict[str, bytes]) -> None:
            mine = sorted(n for n in objects if f"/trace={self.trace}/" in n)
            if mine and store.create(f"test-killed/{self.trace}", b""):
                real(store, {mine[0]: objects[mine[0]]})
                os._exit(1)
            real(store, objects)

        vars(remote)["write_many"] = dying

    def teardown(self, worker: Any) -> None:
        from pipeline.wiring import remote

        vars(remote)["write_many"] = self.real


def _trace_objects(names: dict[str, bytes], trace: str) -> dict[str, bytes | dict[str, object]]:
    """A trace's partitions (bytes) and manifests (but their raw keys) among ``names``."""
    out: dict[str, bytes | dict[str, object]] = {}
    for n, data in names.items():
        if n.startswith("manifests/") and n.endswith(f"/{trace}.json"):
            doc = orjson.loads(data)
            doc.pop("key")
            out[n] = doc
        elif f"/trace={trace}/" in n:
            out[n] = data
    return out


def test_a_worker_killed_mid_write_back_loses_nothing(
    local_run: DataPaths, s3_root: str, external: ExternalCluster
) -> None:
    store = Store(s3_root)
    files = sorted(local_run.raw.glob("*.mcap"))[:2]
    for f in files:
        store.put(f, f"raw/{f.name}")
    victim = files[1].stem
    with Client(external.address) as client:  # type: ignore[no-untyped-call]
        pids = set(client.run(os.getpid).values())
        client.register_plugin(KillMidWriteBack(s3_root, victim))
        try:
            ran = cluster.process_store_on_cluster(store, Settings(), external.address, False)
        finally:
            client.unregister_worker_plugin(KillMidWriteBack.name)
        client.wait_for_workers(2, timeout=120)  # the nanny restarted the dead one
        assert len(pids & set(client.run(os.getpid).values())) == 1  # one worker is new
    assert store.exists(f"test-killed/{victim}")
    # the killed attempt left a partition and no manifest; the rerun on another worker did
    # the whole trace: its stages ran and wrote the local bytes
    assert [m.stage for m in ran if m.trace == victim] == list(STAGES)
    local = {
        p.relative_to(local_run.root).as_posix(): p.read_bytes()
        for p in local_run.root.rglob("*")
        if p.is_file()
    }
    bucket = {n: store.read_bytes(n) for n in store.list()}
    for f in files:
        want = _trace_objects(local, f.stem)
        assert sum(n.startswith("manifests/") for n in want) == len(STAGES)
        assert _trace_objects(bucket, f.stem) == want


def test_train_on_a_bucket_with_the_external_cluster(
    live_dataset: DataPaths,
    s3_root: str,
    s3_env: dict[str, str],
    external: ExternalCluster,
    tmp_path: Path,
) -> None:
    """``sitcost train --scheduler`` on a bucket: the training queries run on a worker against
    the bucket, the per-arc fits on the workers; the models are the local training's bytes."""
    local = tmp_path / "lobby"
    shutil.copytree(live_dataset.root, local)
    shutil.rmtree(local / "models")
    store = Store(s3_root)
    list(copy_root(local, store))
    args = ("train", "--min-events", "25")
    here, _ = _sitcost_from(tmp_path / "local", s3_env, "--data", str(local), *args)
    there, _ = _sitcost_from(
        tmp_path / "client", s3_env, "--data", s3_root, *args, "--scheduler", external.address
    )
    assert there == here
    models = {
        p.relative_to(local).as_posix(): p.read_bytes()
        for p in (local / "models").rglob("*")
        if p.is_file()
    }
    assert any(n.startswith("models/trees/") for n in models)
    assert {n: store.read_bytes(n) for n in store.list("models")} == models
