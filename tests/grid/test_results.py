"""The grid.json builder on real protocol output, and the tuner's refusal of test maps."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.core.errors import GridMapError
from pipeline.grid.env import ENV_VERSION
from pipeline.grid.maps import SCALED_MAPS, load_scaled_maps, procedural_map
from pipeline.grid.protocol import run_protocol
from pipeline.grid.results import STUDY_K, build_report, confirmation, environment
from pipeline.grid.tune import best_of_log, evaluate, grid


def test_report_has_every_planner_the_study_rows_and_shares_against_sastar(tmp_path: Path) -> None:
    maps = [procedural_map(32, 32, 0.2, seed=s) for s in range(2)]
    test = tmp_path / "test"
    run_protocol(maps, [0, 1], [0, 25], ["astar", "sastar", "sastar-study", "observant"], test,
                 progress=None)  # fmt: skip
    (tmp_path / "tune").mkdir()
    (tmp_path / "tune" / "t1.txt").write_text(
        "{'wait': 5}  success 0.500  steps 100.0  per K 1.000 0.000\n"
        "2 configs x 20 maps x 10 seeds x [0, 50]: 9 s\n"
    )
    env = {"env_version": ENV_VERSION}
    doc = build_report({"test": test, "train": tmp_path / "none"}, tmp_path / "tune",
                       tmp_path / "none.json", None, "observant", env)  # fmt: skip
    assert doc["env_version"] == ENV_VERSION and doc["environment"] == env
    assert set(doc["planners"]) == {"astar", "sastar", "sastar-study", "observant"}
    assert doc["planners"]["observant"]["parameters"]["wait"] == 5.0
    assert "row just below" in doc["planners"]["sastar-study"]["description"]
    assert [r["k"] for r in doc["study_policy"]["rows"]] == list(STUDY_K)
    assert "training_check" not in doc and "train" not in doc
    rows = doc["test"]["rows"]
    assert doc["test"]["planners"][:3] == ["astar", "sastar", "sastar-study"]
    assert {(r["k"], r["planner"]) for r in rows} == {
        (k, p) for k in (0, 25) for p in ("astar", "sastar", "sastar-study", "observant")
    }
    mine = [r for r in rows if r["planner"] == "observant"]
    assert all(r["episodes"] == 4 for r in mine)
    shares = [r["fewer_share_vs_sastar"] + r["equal_share_vs_sastar"] + r["more_share_vs_sastar"]
              + r["both_failed_share_vs_sastar"] for r in mine]  # fmt: skip
    assert shares == pytest.approx([1.0, 1.0])
    check = doc["target_check"]
    assert [c["k"] for c in check] == [0, 25] and check[0]["study_success_rate"] == 0.93
    published = {(c["planner"], c["k"]): c for c in doc["published_check"]}
    astar25 = published[("astar", 25)]
    assert astar25["study_success_rate"] == 0.38 and astar25["tolerance"] == 0.03
    assert astar25["difference"] == pytest.approx(astar25["success_rate"] - 0.38)
    assert published[("astar", 0)]["study_success_rate"] == 1.0
    sastar25 = published[("sastar-study", 25)]
    assert sastar25["study_success_rate"] == 0.88 and sastar25["tolerance"] == 0.04
    assert sastar25["within_tolerance"] == (abs(sastar25["success_rate"] - 0.88) <= 0.04)
    assert doc["parameter_choice"]["rounds"][0]["configs"][0]["success_per_k"] == [1.0, 0.0]
    flat = {(r["planner"], r["k"]) for r in doc["summary"]}  # what the report page draws
    assert ("study-policy", 200) in flat and ("observant", 25) in flat
    assert ("study-A*", 25) in flat


@pytest.mark.skipif(not SCALED_MAPS.exists(), reason="needs the shared scaled maps")
def test_environment_section_measures_the_blocked_cell_shares() -> None:
    env = environment(seeds=1, k=100)
    cells = env["blocked_cells"]
    assert env["env_version"] == ENV_VERSION
    # the study's placement: most free cells are blocked at some time, over a third at once
    assert 0.8 < cells["ever_blocked_share_of_free_cells"] < 0.95
    assert 0.3 < cells["blocked_at_one_moment_share_of_free_cells"] < 0.45


@pytest.mark.skipif(not SCALED_MAPS.exists(), reason="needs the shared scaled maps")
def test_tuning_refuses_the_test_maps() -> None:
    tribes = load_scaled_maps()["sc1-Tribes"]
    with pytest.raises(GridMapError, match="training maps only"):
        evaluate(grid(wait=[5.0]), [tribes], [1000], [50])


def test_confirmation_compares_the_last_rounds_best_with_the_planners_parameters() -> None:
    best = {"planner": "sastar-costed", "wait": 5.0, "doubt": 2.0, "doubt_n": 4}
    rounds = [{"round": "t1", "best": {"wait": 3.0}}, {"round": "t2", "best": best}]
    same = confirmation(rounds, "observant")
    assert same["matches"] is True and same["chosen"] == {"wait": 5.0, "doubt": 2.0, "doubt_n": 4}
    other = confirmation([*rounds, {"round": "t3", "best": {"doubt": 6.0}}], "observant")
    assert other["matches"] is False and other["planner_parameters"] == {"doubt": 2.0}
    assert confirmation([], "observant")["matches"] is None


def test_the_next_round_starts_from_the_logged_best_and_unfinished_logs_are_refused(
    tmp_path: Path,
) -> None:
    log = tmp_path / "t1.txt"
    log.write_text(
        "{'wait': 5}  success 0.5  steps 1.0  per K 0.5\nbest: {'wait': 5, 'doubt': 2.0}\n"
    )
    assert best_of_log(log) == {"wait": 5, "doubt": 2.0}
    log.write_text("{'wait': 5}  success 0.5  steps 1.0  per K 0.5\n")
    with pytest.raises(GridMapError, match=r"t1\.txt: no 'best:' line"):
        best_of_log(log)
    with pytest.raises(GridMapError, match=r"t9\.txt: cannot read"):
        best_of_log(tmp_path / "t9.txt")
