"""The small dataset trained once for the learning study's tests, and its oracle."""

from __future__ import annotations

import pytest

from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import dataset_world
from pipeline.model.settings import TrainingSettings
from pipeline.studies.evaluate import truth_rows
from pipeline.studies.learning.truth import OraclePlanner, true_model
from pipeline.wiring.shells import train_stage


@pytest.fixture(scope="session")
def trained(small_dataset: DataPaths) -> DataPaths:
    train_stage(small_dataset, TrainingSettings(min_events=5))
    return small_dataset


@pytest.fixture(scope="session")
def oracle(trained: DataPaths) -> OraclePlanner:
    world = dataset_world(trained)
    return OraclePlanner(world, true_model(world, truth_rows(trained), str(trained.root)))
