"""Foxglove: every channel schema passes the rules of Foxglove's JSON Schema parser, and
Foxglove's own TypeScript libraries read every trace and validate every well-known message."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import orjson
import pytest
from mcap.reader import make_reader

from pipeline.core import paths
from pipeline.formats import foxglove
from pipeline.formats.trace import TOPICS, schema_text
from tests import lobby_events as le
from tests.foxglove_js import JS, installed, read_with_foxglove

SCALARS = {"boolean", "string", "number", "integer"}


def _scalar(kind: object) -> bool:
    return isinstance(kind, str) and kind in SCALARS


def parser_faults(schema: dict[str, Any], where: str = "") -> list[str]:
    """What Foxglove's parseJsonSchema (the app's mcap-support package) refuses in a schema:
    a non-object top level, an object without ``properties``, a field whose type is not one
    of boolean/string/number/integer/object/array (a list of types included), an array whose
    items are not such a type, a ``oneOf`` field that is not an enum of numeric constants."""
    if schema.get("type") != "object":
        return [f"{where or '/'}: type is {schema.get('type')!r}, not 'object'"]
    props = schema.get("properties")
    if not isinstance(props, dict):
        return [f"{where or '/'}: object without properties"]
    faults: list[str] = []
    for name, field in props.items():
        at = f"{where}/{name}"
        if "oneOf" in field:
            if not all(isinstance(alt.get("const"), int | float) for alt in field["oneOf"]):
                faults.append(f"{at}: oneOf alternatives must be numeric constants")
            continue
        kind = field.get("type")
        if kind == "object":
            faults += parser_faults(field, at)
        elif kind == "array":
            items = field.get("items", {})
            if items.get("type") == "object":
                faults += parser_faults(items, f"{at}[]")
            elif "oneOf" in items:
                if not all(isinstance(a.get("const"), int | float) for a in items["oneOf"]):
                    faults.append(f"{at}[]: oneOf alternatives must be numeric constants")
            elif not _scalar(items.get("type")):
                faults.append(f"{at}[]: unsupported item type {items.get('type')!r}")
        elif not _scalar(kind):
            faults.append(f"{at}: unsupported type {kind!r}")
    return faults


def test_the_rules_catch_what_foxglove_dropped() -> None:
    # the schemas of issue #14 as they were: Foxglove showed "Error in topic" for both
    old_observation = {"title": "Observation", "oneOf": [{"type": "object", "properties": {}}]}
    old_extra = {
        "type": "object",
        "properties": {"extra": {"type": "object", "additionalProperties": {"type": "number"}}},
    }
    assert parser_faults(old_observation) == ["/: type is None, not 'object'"]
    assert parser_faults(old_extra) == ["/extra: object without properties"]
    assert parser_faults({"type": "object", "properties": {"x": {"type": ["number", "string"]}}})


def test_every_channel_schema_passes_foxglove_parser_rules(small_raw: Path) -> None:
    declared = {n: orjson.loads(schema_text(n)) for n in (TOPICS | foxglove.WELL_KNOWN).values()}
    for name, schema in declared.items():
        assert parser_faults(schema) == [], name
    seen = set()
    for f in sorted(small_raw.glob("*.mcap")):
        with open(f, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None
        for sch in summary.schemas.values():
            assert parser_faults(json.loads(sch.data)) == [], (f.name, sch.name)
            seen.add(sch.name)
    assert seen == set(declared)


def test_belief_states_and_scene() -> None:
    assert foxglove.belief_states([3, 7, 9, 12], [0.2, 0.5, 0.2, 0.1]) == [7, 3, 9, 12]
    assert foxglove.belief_states([5, 6], [0.005, 0.995]) == [6]
    many = list(range(40))
    assert len(foxglove.belief_states(many, [1 / 40] * 40)) == foxglove.BELIEF_POSES
    world = le.world()
    scene = foxglove.scene_update(world, 1_709_571_600_123_456_789, {12: 4.0, 13: 1.5})
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {f"arc-{a}" for a in world.arcs} | {"nodes"}
    red, amber = ents["arc-12"]["lines"][0], ents["arc-13"]["lines"][0]
    assert red["color"]["r"] == foxglove.COST_RGBA[3][0]
    assert amber["color"]["r"] == foxglove.COST_RGBA[1][0]
    assert ents["arc-12"]["timestamp"] == {"sec": 1_709_571_600, "nsec": 123_456_789}
    meta = {kv["key"]: kv["value"] for kv in ents["arc-12"]["metadata"]}
    assert meta["weight"] == "4.000" and meta["arc"] == "12"
    assert len(ents["nodes"]["texts"]) == len(world.nodes)


def test_foxglove_typescript_reader_validates_every_well_known_message(small_raw: Path) -> None:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: Foxglove's TypeScript reader cannot run")
    assert installed(), (
        f"run `npm ci --prefix {JS}` (make test does it) to install Foxglove's libraries"
    )
    files = sorted(small_raw.glob("*.mcap"))
    got = read_with_foxglove(node, files)
    assert got["files"] == len(files)
    counts = got["messages"]
    n_steps = counts["sitcost.Belief"]
    assert counts["foxglove.SceneUpdate"] == len(files)
    assert counts["foxglove.PoseInFrame"] == counts["foxglove.PosesInFrame"] == n_steps
    assert len(files) <= counts["foxglove.FrameTransforms"] <= n_steps
    assert set(counts) == set((TOPICS | foxglove.WELL_KNOWN).values())


def test_schema_files_are_the_published_ones() -> None:
    # tests/js compares them with @foxglove/schemas; here: the names are the schemas' titles
    for name in foxglove.WELL_KNOWN.values():
        doc = orjson.loads((paths.SCHEMAS / "mcap" / f"{name}.json").read_bytes())
        assert doc["title"] == name
