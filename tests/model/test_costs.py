"""The cost lookup against the scikit-learn trees it was exported from, fallbacks, bad files."""

from __future__ import annotations

from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import orjson
import polars as pl
import pyarrow as pa
import pytest

from pipeline.core.errors import LookupFileError
from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.model import costs
from pipeline.model.costs import FEATURES, CostLookup, Situation
from pipeline.model.settings import TrainingSettings
from pipeline.stages import train
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le

WED_NOON = datetime(2025, 3, 12, 12, 0)


@pytest.fixture(scope="module")
def trained(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[DataPaths, dict[int, train.FittedTree]]:
    dp = le.write_dataset(tmp_path_factory.mktemp("lobby"))
    train_stage(dp, TrainingSettings(min_events=25, seed=0))
    training = db.query(dp, "training_set", min_events=25, half_life_days=None)
    return dp, train.fit_all(training, one_se=False, seed=0, folds=10)


def random_situations(n: int, seed: int) -> list[Situation]:
    """Situations inside the training ranges, with categories every arc saw."""
    rng = np.random.default_rng(seed)
    w = le.world()
    out = []
    for _ in range(n):
        when = le.START + timedelta(
            days=int(rng.integers(le.DAYS)),
            seconds=int(rng.integers(le.HOURS[0] * 3600 + 600, le.HOURS[1] * 3600 - 600)),
        )
        out.append(
            Situation(
                when.replace(tzinfo=None),
                float(rng.uniform(30.5, 39.5)),
                -1,
                str(rng.choice(w.tasks.stops)),
            )
        )
    return out


def test_situation_features_follow_the_events_table() -> None:
    s = Situation(datetime(2025, 3, 16, 12, 30, 15), 33.3, 5, "O4")  # a Sunday
    assert s.category("day_of_week") == 0
    assert s.numeric().tolist() == [45015.0, float(np.float32(33.3)), 2025.0, 3.0, 16.0]


def test_lookup_equals_the_trees(trained: tuple[DataPaths, dict[int, train.FittedTree]]) -> None:
    dp, fitted = trained
    lookup = CostLookup.load(dp.costs)
    assert lookup.tree_arcs() == sorted(fitted)
    compared = 0
    for s in random_situations(200, seed=3):
        got = lookup.weights(s)
        for arc, tree in fitted.items():
            if arc in got.fallbacks:  # e.g. a prior arc -1 unseen by an arc that splits on it
                continue
            assert got.weights[arc] == pytest.approx(tree.predict_situation(s), rel=1e-12)
            compared += 1
    assert compared > 0.9 * 200 * len(fitted)


def test_json_form_answers_the_same(trained: tuple[DataPaths, dict[int, train.FittedTree]]) -> None:
    dp, _ = trained
    a, b = CostLookup.load(dp.costs), CostLookup.load(dp.models / "costs.json")
    for s in random_situations(20, seed=4):
        assert a.weights(s) == b.weights(s)


def test_the_lookup_knows_the_lunch_crowd(
    trained: tuple[DataPaths, dict[int, train.FittedTree]],
) -> None:
    lookup = CostLookup.load(trained[0].costs)
    noon = lookup.weights(Situation(WED_NOON, 35.0, 5, "O4"), [12, 13, 2])
    nine = lookup.weights(Situation(WED_NOON.replace(hour=9), 35.0, 5, "O4"), [12, 13, 2])
    assert noon.weights[12] > 3.5 and noon.weights[13] > 3.5 and noon.weights[2] < 1.2
    assert max(nine.weights.values()) < 1.2


def test_arcs_without_a_tree_get_the_default(
    trained: tuple[DataPaths, dict[int, train.FittedTree]],
) -> None:
    lookup = CostLookup.load(trained[0].costs)
    got = lookup.weights(Situation(WED_NOON, 35.0, 5, "O4"), [12, 40, 999])
    assert got.weights[40] == got.weights[999] == costs.DEFAULT_WEIGHT
    assert got.no_tree == (40, 999)


def test_out_of_range_values_are_clamped_and_reported(
    trained: tuple[DataPaths, dict[int, train.FittedTree]],
) -> None:
    dp, fitted = trained
    lookup = CostLookup.load(dp.costs)
    night = Situation(datetime(2025, 3, 12, 3, 0), 35.0, -1, "O4")  # data are 08:00-17:00
    got = lookup.weights(night)
    assert set(got.fallbacks) == set(fitted)
    assert all("ct_s 10800 outside the training range" in r[0] for r in got.fallbacks.values())
    for arc, tree in fitted.items():  # clamping reaches the leaf the tree itself reaches
        assert got.weights[arc] == pytest.approx(tree.predict_situation(night), rel=1e-12)
    later = lookup.weights(Situation(datetime(2031, 3, 12, 12, 0), 35.0, -1, "O4"), [12])
    assert any(r.startswith("year 2031") for r in later.fallbacks[12])
    assert later.weights[12] > 3.5


def goal_tree() -> tuple[train.FittedTree, pl.DataFrame]:
    """An arc whose weight depends on the goal (O2, O4: 3; others: 1) and time (after 12: +1)."""
    rng = np.random.default_rng(2)
    n = 400
    goals = rng.choice(["O1", "O2", "O3", "O4"], n)
    ct = rng.integers(8 * 3600, 16 * 3600, n)
    y = np.where(np.isin(goals, ["O2", "O4"]), 3.0, 1.0) + (ct > 12 * 3600) + rng.normal(0, 0.05, n)
    X = pl.DataFrame(
        {f: np.full(n, 2025 if f == "year" else 3, dtype=np.int32) for f in FEATURES}
    ).with_columns(
        goal=pl.Series(goals),
        ct_s=pl.Series(ct.astype(np.int32)),
        speed_cm_s=pl.Series(np.full(n, 35.0, dtype=np.float32)),
    )
    return train.fit_arc_tree(X, y, np.ones(n), seed=0), X


def test_unseen_category_averages_and_is_reported() -> None:
    tree, _ = goal_tree()
    table = pa.Table.from_pylist(train.leaf_rows(7, tree), schema=costs.leaf_schema())
    lookup = CostLookup(table)
    when = datetime(2025, 3, 3, 10, 0)  # a Monday; day_of_week 1 is the only one in training
    seen = lookup.weights(Situation(when, 35.0, 3, "O2"))
    assert seen.fallbacks == {} and seen.weights[7] == pytest.approx(3.0, abs=0.1)
    unseen = lookup.weights(Situation(when, 35.0, 3, "Z9"))
    assert unseen.fallbacks[7] == ("goal 'Z9' unseen: averaged over the leaves of its categories",)
    morning = [r for r in train.leaf_rows(7, tree) if r["ct_s_hi"] is not None]
    expect = sum(r["weight"] * r["sample_weight"] for r in morning) / sum(
        r["sample_weight"] for r in morning
    )
    assert unseen.weights[7] == pytest.approx(expect) and 1.5 < expect < 2.5
    unknown = lookup.weights(Situation(when, 35.0, 3, None))
    assert unknown.weights[7] == unseen.weights[7]
    assert "goal unspecified" in unknown.fallbacks[7][0]


def corrupt(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_bad_lookup_files_are_clear_errors(
    trained: tuple[DataPaths, dict[int, train.FittedTree]], tmp_path: Path
) -> None:
    dp, _ = trained
    good = dp.costs.read_bytes()
    bad = {
        "truncated.parquet": good[: len(good) // 2],
        "garbage.parquet": b"PAR1 not really",
        "garbage.json": b"{not json",
        "foreign.json": b'{"format": "something-else"}',
    }
    for name, data in bad.items():
        path = corrupt(tmp_path / name, data)
        with pytest.raises(LookupFileError, match=str(path)):
            CostLookup.load(path)
    with pytest.raises(LookupFileError, match="not found"):
        CostLookup.load(tmp_path / "missing.parquet")
    events = next(dp.events.glob("trace=*/part-0.parquet"))
    with pytest.raises(LookupFileError, match="schema differs"):
        CostLookup.load(events)


def test_rows_that_break_the_contract_are_refused() -> None:
    tree, _ = goal_tree()
    rows = train.leaf_rows(7, tree)
    rows[0]["weight"] = -1.0
    with pytest.raises(LookupFileError, match="finite and positive"):
        CostLookup(pa.Table.from_pylist(rows, schema=costs.leaf_schema()), "x.parquet")
    with pytest.raises(LookupFileError, match="duplicate"):
        CostLookup(pa.Table.from_pylist(rows[1:] + rows[1:2], schema=costs.leaf_schema()))


def test_empty_lookup_gives_defaults(tmp_path: Path) -> None:
    path = tmp_path / "costs.parquet"
    costs.write_lookup(costs.leaf_schema().empty_table(), path, tmp_path / "costs.json")
    for p in (path, tmp_path / "costs.json"):
        got = CostLookup.load(p).weights(Situation(WED_NOON, 35.0), [1, 2])
        assert got.weights == {1: 1.0, 2: 1.0} and got.no_tree == (1, 2)


def test_levels_and_errors_of_a_lookup_are_checked(tmp_path: Path) -> None:
    tree, _ = goal_tree()
    rows = train.leaf_rows(7, tree)
    assert {r["level"] for r in rows} == {"arc"} and all(r["se"] >= 0 for r in rows)
    bad_se = [dict(r, se=float("nan")) for r in rows]
    with pytest.raises(LookupFileError, match="standard errors"):
        CostLookup(pa.Table.from_pylist(bad_se, schema=costs.leaf_schema()), "x.parquet")
    mixed = [dict(rows[0], level="type"), *rows[1:]]
    with pytest.raises(LookupFileError, match="one level"):
        CostLookup(pa.Table.from_pylist(mixed, schema=costs.leaf_schema()), "x.parquet")
    table = pa.Table.from_pylist(rows, schema=costs.leaf_schema())
    settings = costs.TrainingSettings(min_events=40, prior="flat")
    costs.write_lookup(table, tmp_path / "c.parquet", tmp_path / "c.json", settings)
    assert CostLookup.load(tmp_path / "c.parquet").settings == settings
    doc = orjson.loads((tmp_path / "c.json").read_bytes())
    assert doc["training"]["min_events"] == 40
    doc["training"]["prior"] = "wishful"
    (tmp_path / "c.json").write_bytes(orjson.dumps(doc))
    with pytest.raises(LookupFileError, match="training prior 'wishful'"):
        CostLookup.load(tmp_path / "c.json")
