"""Report fixtures: the six small traces plus the lobby events dataset, trained, with their
recovery and learning reports, and the report built from them once per session.

Six simulated traces hold about ten traversals per arc, too few for a tree; the lobby events
(tests/lobby_events.py: lunch-time lobby arcs four times as slow) added as five more traces give
trees with real splits to draw.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import orjson
import pytest

from pipeline.core.paths import DataPaths
from pipeline.interfaces.report.build import build_report
from pipeline.studies.evaluate import evaluate_recovery
from pipeline.studies.learning import learning_report
from pipeline.wiring.shells import train_stage
from tests import lobby_events

REPORTS = ("recovery", "learning", "grid")
# The grid testbed's summary format (pipeline/grid/protocol.py): one row per (k, planner, versus).
GRID = {
    "maps": ["m1", "m2"],
    "seeds": [0, 1],
    "horizon": 64,
    "summary": [
        {
            "k": k,
            "planner": p,
            "episodes": 4,
            "success_rate": s,
            "mean_steps": n,
            "optimal_share": 0.5,
            "versus": "sastar" if p == "astar" else "astar",
        }
        for k, p, s, n in (
            (0, "astar", 1.0, 20.0),
            (0, "sastar", 1.0, 20.0),
            (10, "astar", 0.5, 40.0),
            (10, "sastar", 0.75, 30.0),
        )
    ],
}


def build(dp: DataPaths, out: Path, reports: dict[str, Path] | Path) -> list[Path]:
    """build_report with the JSON reports: as json_reports gives them, or one path for all three
    (a missing or foreign file: the pages get their notices)."""
    given = reports if isinstance(reports, dict) else dict.fromkeys(REPORTS, reports)
    return build_report(
        dp, out, recovery=given["recovery"], learning=given["learning"], grid=given["grid"]
    )


@pytest.fixture(scope="session")
def trained_small(small_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """A copy of the six processed traces (with their raw files, for the trace viewer) and the
    lobby events, trained."""
    root = tmp_path_factory.mktemp("report-data") / "small"
    shutil.copytree(small_dataset.root, root)
    dp = lobby_events.write_dataset(root)
    train_stage(dp)
    return dp


@pytest.fixture(scope="session")
def json_reports(
    trained_small: DataPaths, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Path]:
    """recovery.json and learning.json keyed by dataset as `make eval/learning` write them,
    and a grid.json."""
    folder = tmp_path_factory.mktemp("report-json")
    key = trained_small.root.name
    recovery = evaluate_recovery(trained_small)
    learning = learning_report(trained_small, tasks=4, curve=(3,), folds=5)
    out = {
        "recovery": folder / "recovery.json",
        "learning": folder / "learning.json",
        "grid": folder / "grid.json",
    }
    out["recovery"].write_bytes(orjson.dumps({key: recovery}))
    out["learning"].write_bytes(orjson.dumps({key: learning}))
    out["grid"].write_bytes(orjson.dumps(GRID))
    return out


@pytest.fixture(scope="session")
def report_dir(
    trained_small: DataPaths,
    json_reports: dict[str, Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> Path:
    """The report of the trained small dataset with every JSON report present."""
    out = tmp_path_factory.mktemp("report-html")
    build(trained_small, out, json_reports)
    return out
