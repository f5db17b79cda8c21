"""The training settings: light to import (the CLI's option defaults), checked, round-tripped."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline.core.errors import LookupFileError
from pipeline.model.settings import TrainingSettings


def test_importing_the_settings_imports_no_numerical_library() -> None:
    code = (
        "import sys, pipeline.model.settings; "
        "print(sorted(m for m in ('numpy', 'polars', 'pyarrow', 'sklearn', 'numba') "
        "if m in sys.modules))"
    )
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert got.stdout.strip() == "[]"


def test_settings_round_trip_through_their_json_form() -> None:
    s = TrainingSettings(min_events=5, one_se=True, half_life_days=3.0, seed=2, folds=4)
    assert TrainingSettings.from_json(s.to_json(), "costs.json") == s


@pytest.mark.parametrize(
    ("doc", "fault"),
    [
        ({"prior": "shrunk"}, "not one of pooled, flat"),
        ({"min_events": 0}, "must be >= 1"),
        ({"folds": 0}, "must be >= 1"),
        ({"min_event": 25}, "object of known keys"),
        ([25], "object of known keys"),
    ],
)
def test_bad_settings_are_one_line_errors(doc: object, fault: str) -> None:
    with pytest.raises(LookupFileError, match=fault):
        TrainingSettings.from_json(doc, "costs.json")
