"""The train shell: it writes what the pure stage returns, reproducibly, and keeps no stale tree."""

from __future__ import annotations

import shutil
from dataclasses import asdict
from pathlib import Path

import orjson
import pyarrow.parquet as pq
import pytest

from pipeline.core.atomic import json_bytes
from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.model.costs import CostLookup
from pipeline.model.settings import TrainingSettings
from pipeline.stages import train
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le


@pytest.fixture(scope="module")
def dp(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    return le.write_dataset(tmp_path_factory.mktemp("lobby"))


def test_train_stage_is_reproducible_and_reports(dp: DataPaths) -> None:
    first = train_stage(dp, TrainingSettings(min_events=25, seed=0))
    snapshot = {p: p.read_bytes() for p in first.files}
    again = train_stage(dp, TrainingSettings(min_events=25, seed=0))
    assert again == first
    assert {p: p.read_bytes() for p in again.files} == snapshot
    assert (
        first.arcs_with_trees == len(le.COUNTS) - len(le.SPARSE)
        and first.arcs_left_out == le.SPARSE
    )
    assert (first.events_min, first.events_max) == (40, 400)
    assert 1 <= first.mean_leaves <= 4
    assert first.mean_nodes == pytest.approx(2 * first.mean_leaves - 1)
    doc = orjson.loads((dp.trees / "arc-12.json").read_bytes())
    assert len(doc["cv"]["alphas"]) == len(doc["cv"]["mean_mse"]) == len(doc["cv"]["leaves"])
    assert doc["chosen"]["leaves"] == doc["cv"]["leaves"][doc["chosen"]["index"]]


def test_the_shell_writes_what_train_all_returns_and_train_all_writes_nothing(
    tmp_path: Path,
) -> None:
    dp = le.write_dataset(tmp_path / "lobby")
    settings = TrainingSettings(min_events=25, seed=0)
    events = db.query(dp, "training_set", min_events=1, half_life_days=None)
    counts = db.query(dp, "arc_events", min_events=settings.min_events)
    before = {p: p.read_bytes() for p in dp.root.rglob("*") if p.is_file()}
    out = train.train_all(events, counts, le.world(), settings)
    assert {p: p.read_bytes() for p in dp.root.rglob("*") if p.is_file()} == before
    result = train_stage(dp, settings, world=le.world())
    assert pq.read_table(dp.costs).equals(out.table)
    assert out.settings == CostLookup.load(dp.costs).settings == settings
    assert {p.name for p in dp.trees.glob("*.json")} == {f"arc-{a}.json" for a in out.trees}
    for arc, doc in out.trees.items():
        assert (dp.trees / f"arc-{arc}.json").read_bytes() == json_bytes(doc)
    assert asdict(result) == {**asdict(out.summary), "files": result.files}


def test_fewer_trees_remove_stale_tree_files(dp: DataPaths) -> None:
    train_stage(dp, TrainingSettings(min_events=25))
    result = train_stage(dp, TrainingSettings(min_events=200))
    assert sorted(p.name for p in dp.trees.glob("*.json")) == ["arc-12.json", "arc-13.json"]
    assert result.arcs_with_trees == 2


def test_training_on_a_bucket_writes_the_models_a_local_training_writes(
    live_dataset: DataPaths, s3_root: str, tmp_path: Path
) -> None:
    from pipeline.core.store import Store
    from pipeline.interfaces.commands.root import copy_root

    local = DataPaths(tmp_path / "lobby")
    shutil.copytree(live_dataset.root, local.root)
    store = Store(s3_root)
    list(copy_root(local.root, store))  # with the trees of its own training
    settings = TrainingSettings(min_events=200)  # fewer trees: the others' objects must go
    here, there = train_stage(local, settings), train_stage(store, settings)
    assert asdict(there) == {
        **asdict(here),
        "files": tuple(p.relative_to(local.root) for p in here.files),
    }
    models = {
        p.relative_to(local.root).as_posix(): p.read_bytes()
        for p in local.models.rglob("*")
        if p.is_file()
    }
    assert {n: store.read_bytes(n) for n in store.list("models")} == models
    assert sorted(store.list("models/trees")) == [
        "models/trees/arc-12.json",
        "models/trees/arc-13.json",
    ]
