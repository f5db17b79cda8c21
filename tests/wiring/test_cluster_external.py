"""The pipeline on an external Dask cluster (``dask scheduler`` + two ``dask worker`` processes,
each in its own working directory) whose workers share no folder with the client."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from distributed import Client

from pipeline.core.errors import ClusterError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.wiring import cluster
from pipeline.wiring.run import STAGES, Settings
from tests.cluster_harness import ExternalCluster, clean_environ, external_cluster
from tests.s3server import environ_with
from tests.wiring.test_bucket import _upload_raw, assert_same_as_local
from tests.wiring.test_cluster import output_files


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


def test_local_root_on_the_external_cluster(
    small_dataset: DataPaths, tmp_path: Path, external: ExternalCluster
) -> None:
    """A local data root (here every process sees the same disk): the same bytes as one process."""
    files = sorted(small_dataset.raw.glob("*.mcap"))[:2]
    one = DataPaths(tmp_path / "one")
    from pipeline.wiring.run import process_traces

    process_traces(one, files, Settings(), progress=False)
    dp = DataPaths(tmp_path / "cluster")
    cluster.process_traces_on_cluster(dp, files, Settings(), external.address, progress=False)
    assert output_files(dp.root) == output_files(one.root)


def _data_files(folder: Path) -> list[str]:
    """Files under a worker's folder that hold data (a scratch root left behind)."""
    return [str(p) for p in folder.rglob("*") if p.is_file() and p.suffix in (".parquet", ".mcap")]


def test_bucket_on_the_external_cluster_gives_the_local_bytes(
    small_dataset: DataPaths, s3_root: str, external: ExternalCluster
) -> None:
    store = Store(s3_root)
    _upload_raw(store, small_dataset.raw)
    ran = cluster.process_store_on_cluster(store, Settings(), external.address, progress=False)
    assert_same_as_local(store, small_dataset)
    assert sorted({m.trace for m in ran}) == sorted(
        f.stem for f in small_dataset.raw.glob("*.mcap")
    )
    assert {(m.stage, m.status) for m in ran} <= {(s, "ok") for s in STAGES}
    for d in external.worker_dirs:  # every scratch root removed: the data is only the bucket
        assert _data_files(d) == []
    before = store.list()
    assert (
        cluster.process_store_on_cluster(store, Settings(), external.address, progress=False) == []
    )
    assert store.list() == before


def test_a_worker_that_cannot_read_the_store_is_refused(
    s3_root: str, external: ExternalCluster
) -> None:
    store = Store(s3_root)
    with Client(external.address) as client:  # type: ignore[no-untyped-call]
        with pytest.raises(ClusterError, match=r"cannot read s3://\S+/raw/none\.mcap: no such"):
            cluster.check_workers(client, store, ["raw/none.mcap"])
        store.write_bytes("raw/one.mcap", b"x")
        assert cluster.check_workers(client, store, ["raw/one.mcap"]) == 2
