"""The learning loop: new runs planned with the learned costs join the dataset and the trees."""

from __future__ import annotations

from pathlib import Path

from pipeline.formats.trace import read_trace
from pipeline.model.costs import CostLookup
from pipeline.model.datasets import load_recipe
from pipeline.model.settings import TrainingSettings
from pipeline.studies.loop import learning_loop
from pipeline.wiring.shells import train_stage
from tests.data import processed


def test_a_round_adds_traces_planned_with_learned_costs(small_raw: Path, tmp_path: Path) -> None:
    dp = processed(small_raw, tmp_path / "d", 4)
    train_stage(dp, TrainingSettings(min_events=5))
    before = dp.costs.read_bytes()
    recipe = load_recipe("default")
    rounds = learning_loop(dp, recipe, rounds=1, per_round=2)
    assert rounds[0]["round"] == 0 and rounds[0]["planned_with_learned_costs"]
    settings = CostLookup.load(dp.costs).settings
    assert settings is not None and settings.min_events == 5  # retrained as it was trained
    new = [dp.raw / f"default-{recipe.n_traces + i:04d}.mcap" for i in range(2)]
    for f in new:
        meta = read_trace(f).meta
        assert meta.extra["planner"] == "Planner.plan_route"
        assert (dp.events / f"trace={f.stem}").exists()
    assert dp.costs.read_bytes() != before  # retrained with the new traces
    again = learning_loop(dp, recipe, rounds=1, per_round=2, mode="explore")
    assert again[0]["round"] == 1 and again[0]["mode"] == "explore"  # continues after round 0
    assert len(list(dp.raw.glob("*.mcap"))) == 8
