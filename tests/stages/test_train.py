"""Per-arc trees: CV pruning, the lobby's lunch pattern, reproducible files, the 1-SE rule."""

from __future__ import annotations

import shutil
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import orjson
import polars as pl
import pytest

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact, db
from pipeline.model import costs
from pipeline.model.costs import FEATURES, CostLookup, Situation, TrainingSettings
from pipeline.stages import train
from pipeline.stages.train import leaves, trees
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le

WED_NOON = datetime(2025, 3, 12, 12, 0)
WED_9 = datetime(2025, 3, 12, 9, 0)
SAT_NOON = datetime(2025, 3, 15, 12, 0)


@pytest.fixture(scope="module")
def dp(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    return le.write_dataset(tmp_path_factory.mktemp("lobby"))


@pytest.fixture(scope="module")
def training(dp: DataPaths) -> pl.DataFrame:
    return db.query(dp, "training_set", min_events=25, half_life_days=None)


@pytest.fixture(scope="module")
def fitted(training: pl.DataFrame) -> dict[int, train.FittedTree]:
    return train.fit_all(training, one_se=False, seed=0, folds=10)


def arc_data(training: pl.DataFrame, arc: int) -> tuple[pl.DataFrame, np.ndarray, np.ndarray]:
    g = training.filter(pl.col("arc") == arc)
    return g.select(FEATURES), g["weight"].to_numpy(), g["sample_weight"].to_numpy()


def test_lobby_tree_learns_the_lunch_crowd(fitted: dict[int, train.FittedTree]) -> None:
    tree = fitted[12]
    split_features = {FEATURES[f] for f in tree.model.tree_.feature if f >= 0}
    assert "ct_s" in split_features
    assert abs(tree.predict_situation(Situation(WED_NOON, 35.0, 5, "O4")) - 4.0) < 0.3
    assert abs(tree.predict_situation(Situation(WED_9, 35.0, 5, "O4")) - 1.0) < 0.15
    assert abs(tree.predict_situation(Situation(SAT_NOON, 35.0, 5, "O4")) - 1.0) < 0.3


def test_pruning_leaves_small_trees(fitted: dict[int, train.FittedTree]) -> None:
    assert fitted[12].n_leaves <= 6  # the truth has 3 regions: before, during, after lunch
    assert fitted[2].n_leaves <= 2  # arc 2 is always ~1
    assert abs(fitted[2].predict_situation(Situation(WED_NOON, 35.0, 1, "O1")) - 1.0) < 0.1
    curve = fitted[12].curve
    assert curve.leaves[0] > 20 and curve.leaves[-1] == 1  # grown large, pruned back
    assert curve.mean_mse[fitted[12].chosen] < curve.mean_mse[-1] / 5


def test_own_pruning_matches_scikit_learn(training: pl.DataFrame) -> None:
    X, y, w = arc_data(training, 12)
    Xm = trees._matrix(X, train.category_orders(X, y, w))
    full = trees._tree(0).fit(Xm, y, sample_weight=w)
    alphas = trees._candidates(full.cost_complexity_pruning_path(Xm, y, sample_weight=w).ccp_alphas)
    sk_leaves = [trees._tree(0, a).fit(Xm, y, sample_weight=w).get_n_leaves() for a in alphas]
    assert train.subtree_leaves(full, alphas).tolist() == sk_leaves
    test = np.arange(y.size) % 4 == 0
    fold = trees._tree(0).fit(Xm[~test], y[~test], sample_weight=w[~test])
    mine = train.heldout_mse(fold, alphas, Xm[test], y[test], w[test])
    brute = [
        np.average(
            (
                trees._tree(0, a).fit(Xm[~test], y[~test], sample_weight=w[~test]).predict(Xm[test])
                - y[test]
            )
            ** 2,
            weights=w[test],
        )
        for a in alphas
    ]
    np.testing.assert_allclose(mine, brute, rtol=1e-12, atol=1e-15)


def test_one_se_tree_is_no_larger(
    training: pl.DataFrame, fitted: dict[int, train.FittedTree]
) -> None:
    one_se = train.fit_all(training, one_se=True, seed=0, folds=10)
    assert one_se.keys() == fitted.keys()
    for arc, tree in one_se.items():
        assert tree.n_leaves <= fitted[arc].n_leaves
    assert abs(one_se[12].predict_situation(Situation(WED_NOON, 35.0, 5, "O4")) - 4.0) < 0.3


def test_categories_are_ranked_by_mean_weight() -> None:
    X = pl.DataFrame({f: [0] * 6 for f in FEATURES}).with_columns(
        goal=pl.Series(["b", "a", "c", "b", "a", "c"]), day_of_week=pl.Series([3, 1, 2, 3, 1, 2])
    )
    y = np.array([5.0, 1.0, 3.0, 5.0, 1.0, 3.0])
    orders = train.category_orders(X, y, np.ones(6))
    assert orders["goal"] == ["a", "c", "b"]
    assert orders["day_of_week"] == [1, 2, 3]
    assert orders["prior_arc"] == [0]


def test_nominal_split_is_a_category_set() -> None:
    rng = np.random.default_rng(1)
    goals = rng.choice(["O1", "O2", "O3", "O4", "O5"], 300)
    y = np.where(np.isin(goals, ["O2", "O4"]), 3.0, 1.0) + rng.normal(0, 0.05, 300)
    X = pl.DataFrame({f: np.zeros(300, dtype=np.int32) for f in FEATURES}).with_columns(
        goal=pl.Series(goals)
    )
    tree = train.fit_arc_tree(X, y, np.ones(300), seed=0)
    assert tree.n_leaves == 2  # one split separates {O2, O4} from the rest: not ordinal by name
    rows = train.leaf_rows(7, tree)
    assert sorted(tuple(r["goal"]) for r in rows) == [("O1", "O3", "O5"), ("O2", "O4")]


def test_without_a_world_train_all_says_the_prior_was_flat(dp: DataPaths) -> None:
    events = db.query(dp, "training_set", min_events=1, half_life_days=None)
    counts = db.query(dp, "arc_events", min_events=25)
    out = train.train_all(events, counts, None, TrainingSettings(prior="pooled"))
    assert out.settings.prior == "flat" and out.summary.arcs_pooled == {
        "corridor": 0,
        "type": 0,
        "global": 0,
    }


def test_age_weighting_changes_the_sample_weights(dp: DataPaths) -> None:
    result = train_stage(dp, TrainingSettings(min_events=200, half_life_days=3.0))
    doc = orjson.loads((dp.trees / "arc-12.json").read_bytes())
    assert result.arcs_with_trees == 2
    assert doc["nodes"]["sample_weight"][0] < doc["nodes"]["events"][0]  # support >= 1 each


def test_one_se_rule_on_a_known_curve() -> None:
    curve = train.CVCurve(
        alphas=np.array([0.0, 1.0, 2.0, 3.0]),
        leaves=np.array([9, 5, 3, 1]),
        mean_mse=np.array([1.0, 0.9, 0.95, 2.0]),
        std_mse=np.full(4, 0.3),
        folds=9,
    )  # one SE = 0.3 / 3 = 0.1
    assert train.chosen_index(curve, one_se=False) == 1
    assert train.chosen_index(curve, one_se=True) == 2


# ------------------------------------------------------------------------- pooled priors
@pytest.fixture(scope="module")
def pooled(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The lobby events with arc 41 twice as slow as every corridor, trained with the prior."""
    df = le.events_frame().with_columns(
        weight=pl.when(pl.col("arc") == 41).then(pl.col("weight") * 2).otherwise(pl.col("weight"))
    )
    return _trained(tmp_path_factory.mktemp("pooled"), df)


def _trained(root: Path, df: pl.DataFrame) -> DataPaths:
    """Events (each with its run in ``trace``) as one staging partition per run, in their
    order, compacted and trained with the pooled prior on wean-lobby."""
    dp = DataPaths(root)
    names = tables.schema("events").names
    for (trace,), part in df.group_by("trace", maintain_order=True):
        part = part.with_columns(event=pl.int_range(part.height, dtype=pl.Int32))
        tables.write_partition("events", dp.events, str(trace), part.select(names))
    compact.compact(dp)
    train_stage(dp, TrainingSettings(min_events=25, seed=0), world=le.world())
    return dp


def test_every_arc_of_the_world_gets_a_level(pooled: DataPaths) -> None:
    lookup = CostLookup.load(pooled.costs)
    levels = lookup.level_of()
    assert set(levels) == set(le.world().arcs)
    assert {a for a, lv in levels.items() if lv == "arc"} == set(le.COUNTS) - set(le.SPARSE)
    # 40 and 41 (10 events each): corridor N alone has too few, so all corridor arcs answer
    assert levels[40] == levels[41] == "type"
    assert levels[60] == "global"  # no door has a single event
    rows = lookup.table.filter(pl.col("arc") == 40)
    assert rows["grp"].unique().to_list() == ["corridor"]
    assert rows["arc_events"].unique().to_list() == [10]


def test_a_pooled_row_states_each_bound_once(pooled: DataPaths) -> None:
    """A pooled cell is an own leaf's region cut by a group leaf's: its rule is the cut, each
    feature bounded once from below and once from above, and it holds just its own situations."""
    table = CostLookup.load(pooled.costs).table.to_dicts()
    rows = [r for r in table if r["rule"] != "true"]
    assert rows and any(r["level"] == "arc" and r["grp"] for r in rows)
    for r in rows:
        for f in costs.NUMERIC:
            assert r["rule"].count(f"{f} >") <= 1 and r["rule"].count(f"{f} <=") <= 1, r["rule"]
        assert r["rule"] == leaves.rule_text(r)


def test_sparse_arcs_are_shrunk_toward_their_group(pooled: DataPaths) -> None:
    lookup = CostLookup.load(pooled.costs)
    s = Situation(WED_9, 35.0, -1, "O4")
    got = lookup.weights(s, [40, 41, 2, 60])
    assert abs(got.weights[40] - 1.0) < 0.15  # like every corridor arc
    own = db.query(pooled, "training_set", min_events=1, half_life_days=None).filter(
        pl.col("arc") == 41
    )
    y, w = own["weight"].to_numpy(), own["sample_weight"].to_numpy()
    own_mean = float((y * w).sum() / w.sum())
    factor = lookup.table.filter(pl.col("arc") == 41)["factor"].unique().to_list()
    # its 10 events say 2, with little noise: pulled toward the group's 1, but only a little
    assert len(factor) == 1 and 1.5 < factor[0] < own_mean
    assert 1.5 < got.weights[41] < own_mean
    assert got.se[60] > got.se[40] > got.se[2] > 0  # never seen > seen 10 times > 40 times
    assert got.levels == {40: "type", 41: "type", 2: "arc", 60: "global"} and got.no_tree == ()


def test_the_group_lends_its_pattern_and_dense_arcs_keep_theirs(pooled: DataPaths) -> None:
    lookup = CostLookup.load(pooled.costs)
    noon = lookup.weights(Situation(WED_NOON, 35.0, 5, "O4"), [12, 13, 2])
    nine = lookup.weights(Situation(WED_9, 35.0, 5, "O4"), [12, 13, 2])
    assert noon.weights[12] > 3.5 and noon.weights[13] > 3.5 and noon.weights[2] < 1.2
    assert max(nine.weights.values()) < 1.2


def test_settings_travel_with_the_lookup(pooled: DataPaths, tmp_path: Path) -> None:
    want = TrainingSettings(min_events=25, seed=0, prior="pooled")
    assert CostLookup.load(pooled.costs).settings == want
    assert CostLookup.load(pooled.models / "costs.json").settings == want
    flat = DataPaths(tmp_path)
    shutil.copytree(pooled.events, flat.events)
    compact.compact(flat)  # staging copied in: its first compaction reads it all
    train_stage(flat, TrainingSettings(min_events=25, prior="flat"), world=le.world())
    lookup = CostLookup.load(flat.costs)
    assert lookup.settings == TrainingSettings(min_events=25, prior="flat")
    got = lookup.weights(Situation(WED_9, 35.0, -1, "O4"), [40, 2])
    assert got.weights[40] == 1.0 and got.no_tree == (40,) and got.levels[40] == "default"
    train_stage(
        flat, TrainingSettings(min_events=25)
    )  # no traces, no world: the prior is flat, and says so
    assert CostLookup.load(flat.costs).settings == TrainingSettings(min_events=25, prior="flat")


# ------------------------------------------------------------------------- open ends of group trees
MON_9, MON_NOON = datetime(2025, 3, 3, 9, 0), datetime(2025, 3, 3, 12, 0)


def _run_event(
    arc: int, weight: float, when: datetime, rng: np.random.Generator, run: str
) -> dict[str, object]:
    """One traversal event of ``arc`` on wean-lobby, in run ``run`` (its ``trace``)."""
    return {**le._row(le.world(), arc, weight, when, rng, [-1], "traversal"), "trace": run}


def _trained_runs(root: Path, rows: list[dict[str, object]]) -> DataPaths:
    """Event rows (each with its run in ``trace``) in time order, written and trained (_trained)."""
    return _trained(root, pl.DataFrame(rows).sort("entry_ns"))


@pytest.fixture(scope="module")
def lunch_edge(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """Lobby events where Mon/Tue/Fri are seen only in the lunch crowd (x4) and the other days
    only outside it (x1, a few at Saturday lunch): the lobby tree's Mon/Tue/Fri leaf has no split
    on the time of day and no event before 11:30. Arcs 12 and 13 have their 30 events on Wed/Thu."""
    rng = np.random.default_rng(3)
    w = le.world()
    rows = []
    for arc in (12, 13, 14, 15, 17, 19, 21, 1, 2, 3, 4, 5):
        for i in range(30 if arc in (12, 13) else 60):
            if arc in (12, 13):
                day, ct = int(rng.choice([2, 3, 9, 10])), int(rng.integers(8 * 3600, 11 * 3600))
            elif arc > 5 and i % 2 == 0:  # Mon/Tue/Fri of three weeks, in the lunch crowd
                day = int(rng.choice([0, 1, 4, 7, 8, 11, 14, 15, 18]))
                ct = int(rng.integers(*le.LUNCH))
            else:  # Wed/Thu/Sat, mornings and afternoons, and Saturday lunch
                day = int(rng.choice([2, 3, 5, 9, 10, 12]))
                ct = int(rng.integers(8 * 3600, 17 * 3600))
                ct = ct if day in (5, 12) or not le.LUNCH[0] <= ct < le.LUNCH[1] else ct - 4 * 3600
            when = le.START + timedelta(days=day, seconds=ct)
            weight = le.true_weight(w.arcs[arc].type, when) * float(rng.lognormal(0.0, 0.05))
            rows.append(_run_event(arc, weight, when, rng, f"day{day:02d}"))  # a run a day
    return _trained_runs(tmp_path_factory.mktemp("lunch_edge"), rows)


def test_a_leaf_open_toward_the_morning_answers_only_where_its_events_are(
    lunch_edge: DataPaths,
) -> None:
    events = db.query(lunch_edge, "training_set", min_events=1, half_life_days=None)
    settings = TrainingSettings(min_events=25, seed=0)
    prior = train.fit_lookup(events, le.world(), settings).priors[12]
    t = prior.tree.model.tree_
    assert prior.key == "lobby/lobby" and t.feature[0] == FEATURES.index("day_of_week")
    leaf = next(r for r in train.leaf_rows(12, prior.tree) if 1 in (r["day_of_week"] or []))
    assert leaf["ct_s_lo"] is None and leaf["weight"] > 3.5  # Mon/Tue/Fri: all day, the crowd
    cut = [r for r in prior.rows if 1 in (r["day_of_week"] or [])]
    lobby = events.filter(pl.col("arc").is_in([12, 13, 14, 15, 17, 19, 21]))
    X = lobby.select(FEATURES).with_columns(prior_arc=pl.lit(-1, dtype=pl.Int16))
    inside = [r for r in cut if r["events"] > 0]
    assert len(inside) == 1 and inside[0]["weight"] == leaf["weight"]
    mon_tue_fri = lobby.filter(pl.col("day_of_week").is_in([1, 2, 5]))
    assert inside[0]["ct_s_lo"] < mon_tue_fri["ct_s"].min() <= inside[0]["ct_s_lo"] + 1
    assert inside[0]["ct_s_hi"] == mon_tue_fri["ct_s"].max()
    # before and after its events, the root (the only ancestor) answers: its mean weight
    assert {r["weight"] for r in cut if r["events"] == 0} == {float(t.value[0, 0, 0])}
    # the rows partition the situations: every group event lies in exactly one
    hits = np.sum([train.in_row(r, X) for r in prior.rows], axis=0)
    assert (hits == 1).all()
    # arc 12 (Wed/Thu mornings only) is priced as the crowd at Monday noon, not at 9
    lookup = CostLookup.load(lunch_edge.costs)
    nine = lookup.weights(Situation(MON_9, 35.0, -1, "O4"), [12]).weights[12]
    noon = lookup.weights(Situation(MON_NOON, 35.0, -1, "O4"), [12]).weights[12]
    assert noon > 3.0 and nine < 0.7 * noon
    factor = lookup.table.filter(pl.col("arc") == 12)["factor"].unique().to_list()[0]
    assert nine == pytest.approx(factor * float(t.value[0, 0, 0]))


def test_a_leaf_bounded_by_splits_is_not_cut(pooled: DataPaths) -> None:
    events = db.query(pooled, "training_set", min_events=1, half_life_days=None)
    prior = train.fit_lookup(events, le.world(), TrainingSettings(min_events=25)).priors[12]
    cut = {(r["ct_s_lo"], r["ct_s_hi"], r["weight"]) for r in prior.rows}
    leaves = train.leaf_rows(-1, prior.tree)
    for r in leaves:  # the lunch leaf lies between two splits on the time of day: kept whole
        if r["ct_s_lo"] is not None and r["ct_s_hi"] is not None:
            assert (r["ct_s_lo"], r["ct_s_hi"], r["weight"]) in cut
    assert any(r["ct_s_lo"] is not None and r["ct_s_hi"] is not None for r in leaves)


# ------------------------------------------------------------------------- one run; days a leaf never saw
@pytest.fixture(scope="module")
def one_odd_run(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """30 runs along corridor A (arcs 2 and 3, 6 traversals of each within 12 minutes); in run
    r00 arc 2 is slowed x4 (an obstacle that one time)."""
    rng = np.random.default_rng(0)
    rows = []
    for run in range(30):
        day, ct = int(rng.integers(le.DAYS)), int(rng.integers(8 * 3600, 17 * 3600))
        for i in range(12):
            arc = 2 + i % 2
            when = le.START + timedelta(days=day, seconds=ct + 60 * i)
            weight = (4.0 if run == 0 and arc == 2 else 1.0) * float(rng.lognormal(0.0, 0.1))
            rows.append(_run_event(arc, weight, when, rng, f"r{run:02d}"))
    return _trained_runs(tmp_path_factory.mktemp("one_odd_run"), rows)


def test_a_leaf_of_one_run_answers_from_its_parent(one_odd_run: DataPaths) -> None:
    """Folds of single events keep a leaf for the odd run's situation (its other events predict
    it); one run is one situation, so that leaf answers nowhere and its parent prices it."""
    events = db.query(one_odd_run, "training_set", min_events=1, half_life_days=None)
    trained = train.fit_lookup(events, le.world(), TrainingSettings(min_events=25, seed=0))
    tree, own = trained.trees[2], events.filter(pl.col("arc") == 2)
    X = own.select(FEATURES)
    odd = (own["trace"] == "r00").to_numpy()
    leaf = tree.model.apply(tree.encode(X))
    assert tree.predict(X)[odd].min() > 3.0  # the tree keeps the odd run's leaf
    assert set(leaf[odd].tolist()).isdisjoint(leaf[~odd].tolist())
    rows = train.extent_rows(tree, X, own["sample_weight"].to_numpy(), own["trace"].to_numpy())
    hits = np.array([train.in_row(r, X) for r in rows])
    assert (hits.sum(axis=0) == 1).all()  # still a partition of the situations
    for r, hit in zip(rows, hits, strict=True):
        if hit[odd].any():  # the odd run's situations: an ancestor answers
            assert r["node"] != r["leaf"] and r["node"] not in leaf[odd] and r["weight"] < 2.0
    lookup = CostLookup.load(one_odd_run.costs)
    first = own.filter(pl.col("trace") == "r00").row(0, named=True)
    when = le.START + timedelta(days=int(first["date"]) - le.START.day, seconds=first["ct_s"])
    got = lookup.weights(Situation(when, first["speed_cm_s"], -1, first["goal"]), [2])
    assert got.levels[2] == "arc" and got.weights[2] < 2.0  # parents: the run among others


@pytest.fixture(scope="module")
def no_weekend_lunch(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """60 runs through the lobby over two weeks (the crowd x4 at weekday lunch); weekend runs
    only in the mornings and afternoons. Arc 19 is in every sixth run (too few for a tree)."""
    rng = np.random.default_rng(7)
    w = le.world()
    rows = []
    for run in range(60):
        day, ct = int(rng.integers(14)), int(rng.integers(8 * 3600, 17 * 3600))
        weekend = (le.START + timedelta(days=day)).weekday() >= 5
        if weekend and le.LUNCH[0] - 1800 <= ct < le.LUNCH[1] + 1800:
            ct -= 4 * 3600
        for i, arc in enumerate((12, 13, 14, 15, 17, 21) + ((19,) if run % 6 == 0 else ())):
            when = le.START + timedelta(days=day, seconds=ct + 60 * i)
            weight = le.true_weight(w.arcs[arc].type, when) * float(rng.lognormal(0.0, 0.05))
            rows.append(_run_event(arc, weight, when, rng, str(run)))
    return _trained_runs(tmp_path_factory.mktemp("no_weekend_lunch"), rows)


def test_a_day_the_leaf_never_saw_answers_from_the_ancestor_that_did(
    no_weekend_lunch: DataPaths,
) -> None:
    events = db.query(no_weekend_lunch, "training_set", min_events=1, half_life_days=None)
    trained = train.fit_lookup(events, le.world(), TrainingSettings(min_events=25, seed=0))
    prior = trained.priors[19]
    t = prior.tree.model.tree_
    assert prior.key == "lobby/lobby" and FEATURES.index("day_of_week") not in t.feature.tolist()
    lobby = events.filter(pl.col("arc").is_in([12, 13, 14, 15, 17, 19, 21]))
    X = lobby.select(FEATURES).with_columns(prior_arc=pl.lit(-1, dtype=pl.Int16))
    noon = X.filter(pl.col("ct_s").is_between(*le.LUNCH))
    assert set(noon["day_of_week"].to_list()) <= {1, 2, 3, 4, 5}  # no weekend event at lunch
    weekend = [r for r in prior.rows if r["day_of_week"] == [0, 6]]
    assert weekend and all(r["events"] == 0 for r in weekend)
    ancestors = {float(v) for v in t.value[:, 0, 0]} - {float(r["weight"]) for r in weekend}
    assert all(r["weight"] < 0.7 * 3.9 for r in weekend) and ancestors
    hits = np.sum([train.in_row(r, X) for r in prior.rows], axis=0)
    assert (hits == 1).all()  # the rows still partition the situations
    # arc 12's own tree: its lunch leaf answers Mon-Fri, an ancestor the weekend
    own = events.filter(pl.col("arc") == 12)
    rows = train.extent_rows(
        trained.trees[12],
        own.select(FEATURES),
        own["sample_weight"].to_numpy(),
        own["trace"].to_numpy(),
    )
    sat = pl.DataFrame([costs.situation_row(Situation(SAT_NOON, 35.0, -1, "O4"))])
    (at_sat,) = [r for r in rows if train.in_row(r, sat)[0]]
    assert at_sat["node"] != at_sat["leaf"] and at_sat["events"] == 0
    lookup = CostLookup.load(no_weekend_lunch.costs)
    sat_w = lookup.weights(Situation(SAT_NOON, 35.0, -1, "O4"), [12, 19]).weights
    wed_w = lookup.weights(Situation(WED_NOON, 35.0, -1, "O4"), [12, 19]).weights
    for arc in (12, 19):
        assert wed_w[arc] > 3.5 and sat_w[arc] < 0.7 * wed_w[arc]


@pytest.fixture(scope="module")
def quiet_fast_runs(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The lobby over 45 weekday runs at 30-35 cm/s, 6 events each (morning, the lunch crowd x4,
    afternoon), and 3 quiet runs at 38-39 cm/s: two at Saturday lunch and one at a weekday
    lunch that met no crowd (a holiday). Arc 21 has 10 events: the lobby's group answers it."""
    rng = np.random.default_rng(5)
    rows: list[dict[str, object]] = []

    def run(name: str, day: int, ct: int, speed: float, quiet: bool) -> None:
        for i in range(6):  # one run crosses several lobby arcs at one speed
            when = le.START + timedelta(days=day, seconds=ct + 40 * i)
            slow = 1.0 if quiet else le.true_weight("lobby", when)
            weight = slow * float(rng.lognormal(0.0, 0.1))
            event = _run_event(int(rng.choice([12, 13, 14, 15, 17, 19])), weight, when, rng, name)
            rows.append({**event, "speed_cm_s": speed})

    hours = ((8 * 3600, 11 * 3600), (le.LUNCH[0], le.LUNCH[1] - 600), (14 * 3600, 17 * 3600))
    for day in [7 * week + d for week in range(3) for d in range(5)]:
        for lo, hi in hours:
            name, ct = f"r{len(rows) // 6:03d}", int(rng.integers(lo, hi))
            run(name, day, ct, rng.uniform(30, 35), False)
    quiet = (("q0", 5, 43200, 38.6), ("q1", 12, 45000, 39.1), ("q2", 9, 43200, 38.9))
    for name, day, ct, speed in quiet:
        run(name, day, ct, speed, True)
    for i in range(10):
        when = le.START + timedelta(days=i, hours=9)
        rows.append(_run_event(21, float(rng.lognormal(0.0, 0.1)), when, rng, f"r{i:03d}"))
    return _trained_runs(tmp_path_factory.mktemp("quiet_fast_runs"), rows)


def test_a_group_tree_does_not_tell_runs_apart_by_their_speed(quiet_fast_runs: DataPaths) -> None:
    """The quiet runs share a speed that no crowd run has, so a split on the speed would isolate
    all three of them (a split on the day only two) and price Saturday lunch at the speed of
    the planner's robot as the crowd's ancestor does (3.5, before ARC_SPECIFIC held the speed)."""
    events = db.query(quiet_fast_runs, "training_set", min_events=1, half_life_days=None)
    prior = train.fit_lookup(events, le.world(), TrainingSettings(min_events=25, seed=0)).priors[21]
    assert prior.key == "lobby/lobby"
    split_on = {FEATURES[f] for f in prior.tree.model.tree_.feature if f >= 0}
    assert "day_of_week" in split_on and not split_on & set(train.ARC_SPECIFIC)
    lookup = CostLookup.load(quiet_fast_runs.costs)
    sat, wed = (le.START + timedelta(days=d, hours=12, minutes=30) for d in (5, 2))
    for speed in (31.0, 35.0, 39.0):  # the crowd and its absence, whatever the robot's speed
        assert lookup.weights(Situation(sat, speed, -1, "O4"), [21]).weights[21] < 1.3
        assert lookup.weights(Situation(wed, speed, -1, "O4"), [21]).weights[21] > 3.5


@pytest.fixture(scope="module")
def one_busy_slow_arc(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """Corridor A over 40 runs: arcs 1-3 clear (1.0, 40 events each), arc 4 always slowed x3 and
    traversed 300 times, arc 5 never traversed."""
    rng = np.random.default_rng(11)
    rows = []
    for arc, n, slow in ((1, 40, 1.0), (2, 40, 1.0), (3, 40, 1.0), (4, 300, 3.0)):
        for i in range(n):
            day, ct = int(rng.integers(le.DAYS)), int(rng.integers(8 * 3600, 17 * 3600))
            when = le.START + timedelta(days=day, seconds=ct)
            weight = slow * float(rng.lognormal(0.0, 0.1))
            rows.append(_run_event(arc, weight, when, rng, f"r{i % 40:02d}"))
    return _trained_runs(tmp_path_factory.mktemp("one_busy_slow_arc"), rows)


def test_an_unseen_arc_is_priced_as_the_typical_arc_of_its_group(
    one_busy_slow_arc: DataPaths,
) -> None:
    """The group's events are mostly the busy slow arc's, so their mean is ~2.7; the typical
    arc of the group (the median of its arcs' mean ratios) is clear, and so is the unseen one."""
    events = db.query(one_busy_slow_arc, "training_set", min_events=1, half_life_days=None)
    prior = train.fit_lookup(events, le.world(), TrainingSettings(min_events=25, seed=0)).priors[5]
    assert prior.key == "corridor/A" and prior.tree.n_leaves == 1
    group_mean = float(prior.tree.model.tree_.value[0, 0, 0])
    assert group_mean > 2.4 and 0.3 < prior.center < 0.45  # 1.0 / 2.7 and 3.0 / 2.7
    got = CostLookup.load(one_busy_slow_arc.costs).weights(
        Situation(WED_9, 35.0, -1, "O4"), [1, 4, 5]
    )
    assert got.levels[5] == "corridor" and abs(got.weights[5] - 1.0) < 0.15
    assert abs(got.weights[1] - 1.0) < 0.15 and abs(got.weights[4] - 3.0) < 0.3
