"""Stage keys from code fingerprints: editing a source changes the keys of exactly the stages
that run it (on a copy of the package's real sources)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from pipeline.core import paths
from pipeline.wiring import fingerprint as fp
from pipeline.wiring.shells import STAGES, Settings, stage_code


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
        ("stages/ingest/mcap_trace", {"ingest"}),
        ("stages/ingest/bag", {"ingest"}),
        ("formats/rosbag/reader", {"ingest", "traversals"}),  # a bag's arc recovery reads it
        ("formats/rosbag/config", {"ingest", "viterbi", "traversals"}),  # stages.viterbi imports it
        ("stages/viterbi", {"viterbi", "traversals"}),
        ("stages/traversals", {"traversals"}),
        ("formats/catalog", {"ingest", "viterbi", "traversals"}),
        ("core/tables", {"ingest", "viterbi", "traversals"}),
        ("model/planner", set()),
        ("studies/learning/study", set()),
        ("stages/train/trees", set()),
        ("stages/simulate/run", set()),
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
        (
            "pipeline/stages/train/pooling.py",
            {"train", "report"},
        ),  # the report imports studies.learning
        ("pipeline/stages/train/__init__.py", {"train", "report"}),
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


def test_a_package_counts_as_its_init_and_its_modules_as_themselves(sources: Path) -> None:
    # the train step's root is the package: its __init__ imports every module of it
    whole = fp.closure(("stages/train",))
    assert {"stages/train", "stages/train/lookup", "stages/train/trees"} <= set(whole)
    assert fp.module_file("stages/train") == sources / "pipeline/stages/train/__init__.py"
    # a module of it is what it imports: editing the lookup does not touch the trees' closure
    part = fp.closure(("stages/train/trees",))
    assert "stages/train/trees" in part and "stages/train/lookup" not in part
    assert "stages/train" not in part and "stages/viterbi" not in part


def test_relative_imports_are_followed(sources: Path) -> None:
    probe = sources / "pipeline" / "stages" / "train" / "probe.py"
    probe.write_text("from . import trees\nfrom ..viterbi import viterbi_paths\n")
    fp._imports.cache_clear()
    try:
        got = fp.closure(("stages/train/probe",))
    finally:
        fp._imports.cache_clear()
    assert {"stages/train/trees", "stages/viterbi", "model/pomdp"} <= set(got)


def test_the_train_stamp_changes_with_the_shell_that_writes_the_lookup(sources: Path) -> None:
    """train_stage (wiring/shells.py) writes what training returns: an edit inside it changes
    the train step's code; one elsewhere in the module leaves it alone."""
    shells = sources / "pipeline" / "wiring" / "shells.py"
    text = shells.read_text()

    def train_code() -> str:
        fp.closure.cache_clear()
        return fp.step_code("train")

    before = train_code()
    shells.write_text(text + "\n# edited\n")
    assert train_code() == before
    body = "    s = settings or TrainingSettings()\n"
    assert body in text
    shells.write_text(text.replace(body, body + "    # edited\n"))
    assert train_code() != before
