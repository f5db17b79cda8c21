"""A trained dataset of the default world for the nav2 windows tests: the six processed traces
(their stored world) and the lobby events, trained once per session."""

from __future__ import annotations

import shutil

import pytest

from pipeline.core.paths import DataPaths
from pipeline.stages.train import train_all
from tests import lobby_events as le


@pytest.fixture(scope="session")
def live_dataset(small_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    root = tmp_path_factory.mktemp("live") / "lobby"
    shutil.copytree(small_dataset.root, root, ignore=shutil.ignore_patterns("raw"))
    dp = le.write_dataset(root)
    train_all(dp)
    return dp
