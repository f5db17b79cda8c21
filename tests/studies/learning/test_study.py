"""The learning report as a whole on real traces."""

from __future__ import annotations

from datetime import datetime

import orjson
import pytest

from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.studies.learning.report import parse_report
from pipeline.studies.learning.stats import ORDER
from pipeline.studies.learning.study import learning_report


def test_learning_report_on_real_traces(trained: DataPaths) -> None:
    report = learning_report(trained, tasks=4, curve=(3,), jobs=1, folds=3, repeats=1)
    assert parse_report(orjson.loads(orjson.dumps(report)), "x") == report
    assert report["training"]["min_events"] == 5  # what `train` used, read from the lookup
    assert report["summary"]["ours"]["traces"] == 6
    assert report["summary"]["paper"]["traces"] == 651
    assert [r["rule"] for r in report["findings"]["schedule"]] == [
        "lunch crowd",
        "morning coffee",
        "afternoon coffee",
    ]
    # a weekday rule is also read at the same time on a day it does not hold (Saturday)
    lunch = report["findings"]["schedule"][0]
    inside, other = (datetime.fromisoformat(lunch[k]["when"]) for k in ("inside", "other_day"))
    assert other.weekday() == 5 and other.time() == inside.time()
    b = report["planning_benefit"]
    assert [r["planner"] for r in b["simulation"]["rows"]] == list(ORDER)
    assert b["true_model"]["tasks"] == 16 and b["simulation"]["tasks"] == 4
    oracle = next(r for r in b["true_model"]["rows"] if r["planner"] == "oracle")
    default = next(r for r in b["true_model"]["rows"] if r["planner"] == "default")
    assert oracle["mean_travel_s"] <= default["mean_travel_s"]
    assert [p["traces"] for p in report["learning_curve"]] == [3, 6]
    for key in ("simulation", "simulation_adjusted", "true_model"):
        table = b[key]
        rerouted = table["rerouted"]
        assert rerouted["default"] == 0 and set(rerouted) == set(ORDER)
        assert all(0 <= n <= table["tasks"] for n in rerouted.values())
        rows = {r["planner"]: r for r in table["rows"]}
        assert rows["default"]["saved"] == {"seconds": 0.0, "ci95": [0.0, 0.0]}
        for r in rows.values():
            lo, hi = r["saved"]["ci95"]
            assert lo <= r["saved"]["seconds"] <= hi
            if key != "simulation_adjusted":  # the plain mean difference, to the rounding
                want = rows["default"]["mean_travel_s"] - r["mean_travel_s"]
                assert r["saved"]["seconds"] == pytest.approx(want, abs=0.011)
            if rerouted[r["planner"]] == 0:  # default's routes: default's times, run by run
                assert r["saved"]["seconds"] == 0.0
    with pytest.raises(SitcostError, match="not a sitcost-learning"):
        parse_report({"planning_benefit": {}}, "old.json")
