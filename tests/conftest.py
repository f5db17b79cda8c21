"""Shared fixtures: a handful of real traces of the small world, simulated and processed once."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from pipeline.core.paths import SHARED_DATA, DataPaths
from pipeline.model.datasets import load_recipe
from pipeline.wiring.run import Settings, process_traces, simulate_dataset

SMALL_TRACES = [f"default-{i:04d}" for i in range(6)]


@pytest.fixture(scope="session")
def small_raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six simulated MCAP traces of the default recipe (wean-lobby); read-only for tests."""
    raw = tmp_path_factory.mktemp("small") / "raw"
    simulate_dataset(load_recipe("default"), raw, traces=SMALL_TRACES)
    return raw


@pytest.fixture(scope="session")
def small_dataset(small_raw: Path) -> DataPaths:
    """The six traces ingested and processed through viterbi and traversals."""
    dp = DataPaths(small_raw.parent)
    process_traces(dp, sorted(small_raw.glob("*.mcap")), Settings(), jobs=1, progress=False)
    return dp


@pytest.fixture(scope="session")
def live_dataset(small_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The six traces (for their stored world) and the lobby events, trained: a week whose
    trees split on the time of day (the nav2 windows tests)."""
    from pipeline.wiring.shells import train_stage
    from tests import lobby_events as le

    root = tmp_path_factory.mktemp("live") / "lobby"
    shutil.copytree(small_dataset.root, root, ignore=shutil.ignore_patterns("raw"))
    dp = le.write_dataset(root)
    train_stage(dp)
    return dp


@pytest.fixture
def scratch(tmp_path: Path) -> Iterator[DataPaths]:
    """An empty data root."""
    yield DataPaths(tmp_path / "data")


def shared_mcaps(folder: str) -> list[Path]:
    """MCAP files of a ../shared/data/mcap folder (conformance, rosbag2); skips if absent."""
    root = SHARED_DATA / "mcap" / folder
    files = sorted(root.rglob("*.mcap"))
    if not files:
        pytest.skip(f"{root} not available")
    return files


@pytest.fixture(scope="session")
def s3_env() -> Iterator[dict[str, str]]:
    """A real S3-compatible server (moto's server mode) on 127.0.0.1 for the whole session,
    its endpoint and test credentials set in os.environ while it runs; stopped at the end."""
    import os

    from tests.s3server import ENV_KEYS, s3_server

    with s3_server() as env:
        saved = {k: os.environ.get(k) for k in ENV_KEYS}
        os.environ.update(env)
        try:
            yield env
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


@pytest.fixture
def s3_root(s3_env: dict[str, str], request: pytest.FixtureRequest) -> str:
    """A new, empty bucket on the test server; returns ``s3://<bucket>/root``."""
    import hashlib

    from tests.s3server import make_bucket

    bucket = "t-" + hashlib.sha256(request.node.nodeid.encode()).hexdigest()[:20]
    make_bucket(s3_env, bucket)
    return f"s3://{bucket}/root"
