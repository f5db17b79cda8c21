"""Stage keys from code fingerprints: editing a source changes the keys of exactly the stages
that run it (on a copy of the package's real sources)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from pipeline.core import paths
from pipeline.wiring import fingerprint as fp
from pipeline.wiring.run import STAGES, Settings, stage_code


@pytest.fixture
def sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A copy of pipeline/ and schemas/ that the fingerprints read instead of the real ones."""
    pkg, schemas = tmp_path / "pipeline", tmp_path / "schemas"
    shutil.copytree(paths.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(paths.SCHEMAS, schemas)
    monkeypatch.setattr(paths, "PACKAGE", pkg)
    monkeypatch.setattr(paths, "SCHEMAS", schemas)
    fp.closure.cache_clear()
    stage_code.cache_clear()
    yield tmp_path
    fp.closure.cache_clear()
    stage_code.cache_clear()


def keys() -> dict[str, str]:
    fp.closure.cache_clear()
    stage_code.cache_clear()
    return {s: Settings().key(s) for s in STAGES}


def changed_by(path: Path) -> set[str]:
    """The stages whose key changes when ``path`` gets one more line."""
    before = keys()
    path.write_bytes(path.read_bytes() + b"\n# edited\n")
    after = keys()
    return {s for s in STAGES if before[s] != after[s]}


@pytest.mark.parametrize(
    ("module", "stages"),
    [
        ("stages/ingest", {"ingest"}),
        ("stages/bag", {"ingest"}),
        ("formats/rosbag", {"ingest", "viterbi", "traversals"}),  # stages.viterbi imports it
        ("stages/viterbi", {"viterbi", "traversals"}),
        ("stages/traversals", {"traversals"}),
        ("formats/catalog", {"ingest", "viterbi", "traversals"}),
        ("core/tables", {"ingest", "viterbi", "traversals"}),
        ("model/planner", set()),
        ("studies/learning/study", set()),
        ("stages/train", set()),
        ("interfaces/report/build", set()),
    ],
)
def test_a_changed_module_changes_the_keys_of_the_stages_that_import_it(
    sources: Path, module: str, stages: set[str]
) -> None:
    assert changed_by(sources / "pipeline" / f"{module}.py") == stages


def test_a_changed_channel_schema_changes_only_the_ingest_key(sources: Path) -> None:
    schema = sorted((sources / "schemas" / "mcap").glob("*.json"))[0]
    assert changed_by(schema) == {"ingest"}


def test_the_closure_follows_imports_inside_functions(sources: Path) -> None:
    # run.py imports stages.viterbi inside its stage functions; so does traversals, lazily
    got = fp.closure(("stages/viterbi",))
    assert "stages/viterbi" in got and "model/pomdp" in got
    assert "stages/train" not in got and "model/planner" not in got


def test_keys_are_stable_and_settings_still_count() -> None:
    assert keys() == keys()
    base, other = Settings(), Settings(threshold=0.7)
    assert base.key("ingest") == other.key("ingest")
    assert base.key("viterbi") != other.key("viterbi")


@pytest.mark.parametrize(
    ("source", "steps"),
    [
        ("pipeline/stages/train.py", {"train", "report"}),  # the report imports studies.learning
        ("pipeline/model/costs.py", {"train", "report"}),  # the lookup's table and settings
        ("sql/training_set.sql", {"train", "report"}),
        ("pipeline/interfaces/report/svg.py", {"report"}),
        ("pipeline/interfaces/report/templates/parts.html", {"report"}),
        ("pipeline/interfaces/sql_shell.py", set()),
    ],
)
def test_a_make_step_stamp_changes_with_the_code_of_that_step(
    sources: Path, monkeypatch: pytest.MonkeyPatch, source: str, steps: set[str]
) -> None:
    """make reruns training or the report when its step_code changes (Makefile's
    $(DATA)/.stamps/<step>.code), and only then."""
    shutil.copytree(paths.SQL, sources / "sql")
    monkeypatch.setattr(paths, "SQL", sources / "sql")

    def codes() -> dict[str, str]:
        fp.closure.cache_clear()
        return {step: fp.step_code(step) for step in fp.STEPS}

    before = codes()
    path = sources / source
    edit = {".sql": b"\n-- edited\n", ".html": b"\n{# edited #}\n"}.get(
        path.suffix, b"\n# edited\n"
    )
    path.write_bytes(path.read_bytes() + edit)
    after = codes()
    assert {step for step in fp.STEPS if before[step] != after[step]} == steps
