"""Grid episodes as execution traces: the messages, and the schema gate of the writer."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.errors import SchemaError
from pipeline.grid.env import Instance
from pipeline.grid.maps import procedural_map
from pipeline.grid.protocol import run_episode
from pipeline.grid.tracing import TraceRecorder, record_episode, schema_faults, trace_name
from pipeline.trace import read_trace

INSTANCE = Instance(procedural_map(16, 16, 0.2, seed=1), 0, 5)


def recorded() -> tuple[TraceRecorder, dict[str, object]]:
    rec = TraceRecorder(INSTANCE)
    row = run_episode(INSTANCE, "sastar", observer=rec)
    return rec, row


def test_recorder_writes_one_step_per_decision_plus_the_last_observation() -> None:
    rec, row = recorded()
    assert len(rec.messages) == int(row["steps"]) + 1  # type: ignore[call-overload]
    w = INSTANCE.map.shape[1]
    for step, msgs in rec.messages:
        by_topic = dict(msgs)
        belief, truth = by_topic["/nav/belief"], by_topic["/truth/pose"]
        assert belief == {"step": step, "states": [truth["cell"]], "probs": [1.0]}
        assert truth["cell"] == truth["y"] * w + truth["x"]
        assert by_topic["/nav/situation"]["extra"] == {
            "step": step,
            "K": 5,
            "map": INSTANCE.map.name,
        }
        assert len(by_topic["/nav/observation"]["window"]) == 11
    assert rec.messages[0][1][1][1]["action"] == "wait"
    last = dict(rec.messages[-1][1])["/truth/pose"]
    goal = dict(rec.messages[-1][1])["/nav/observation"]["goal"]
    assert [last["y"], last["x"]] == goal  # the episode ended on the goal


def test_belief_situation_and_truth_follow_the_robot_schemas() -> None:
    rec, _ = recorded()
    faults = schema_faults(rec.messages[3][1])
    assert not [f for f in faults if "Belief" in f or "Situation" in f or "TruePose" in f]


def grid_schemas_missing() -> bool:
    rec, _ = recorded()
    return bool(schema_faults(rec.messages[1][1]))


@pytest.mark.skipif(not grid_schemas_missing(), reason="the schemas accept grid messages")
def test_writer_refuses_until_the_schemas_have_a_grid_form(tmp_path: Path) -> None:
    with pytest.raises(SchemaError, match=r"sitcost\.Action\.json rejects /nav/action"):
        record_episode(INSTANCE, "sastar", tmp_path)
    assert not list(tmp_path.iterdir())  # nothing off-schema, no temporary file


@pytest.mark.skipif(grid_schemas_missing(), reason="schemas/mcap have no grid Action/Observation")
def test_grid_trace_round_trips_through_the_trace_reader(tmp_path: Path) -> None:
    path = record_episode(INSTANCE, "sastar", tmp_path)
    assert path.name == f"{trace_name(INSTANCE, 'sastar')}.mcap"
    contents = read_trace(path, salvage=False)
    assert contents.meta.kind == "grid" and contents.meta.extra["K"] == "5"
    again = record_episode(INSTANCE, "sastar", tmp_path / "again")
    assert again.read_bytes() == path.read_bytes()
