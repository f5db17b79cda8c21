"""The bounded YAML loader: what it refuses before building anything, and what it lets through
(every YAML file the project ships loads through it unchanged)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.core.errors import YamlError
from pipeline.core.paths import REPO
from pipeline.core.yamlsafe import MAX_REASON_FAULT, load_yaml, read_yaml
from tests.hostile_bags import BOMB


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        (BOMB, "an anchor bomb"),
        ("a: " + "[" * 100 + "]" * 100, "nested deeper than 64 levels"),
        (b"\xff\xfe\x00", "not UTF-8 text"),
        ("a: b\0c", "NUL"),
        ("a: [1, 2", "not valid YAML"),
        ("!!python/object:os.system {}", "not valid YAML"),
        ("x" * 100, "over the limit of 64"),
    ],
)
def test_refused_with_a_one_line_fault(text: str | bytes, fault: str) -> None:
    with pytest.raises(YamlError) as err:
        load_yaml(text, "f.yaml", max_bytes=64 if len(text) == 100 else 1 << 20)
    msg = str(err.value)
    assert msg.startswith("f.yaml: ") and fault in msg and "\n" not in msg
    assert len(err.value.fault) <= MAX_REASON_FAULT


def test_aliases_count_as_what_they_stand_for() -> None:
    text = "a: &a [1, 2, 3]\nb: [*a, *a, *a]\n"
    assert load_yaml(text, "f")["b"][2] == [1, 2, 3]
    with pytest.raises(YamlError, match="more than 10 nodes"):
        load_yaml(text, "f", max_nodes=10)
    with pytest.raises(YamlError, match="aliases are not allowed"):
        load_yaml(text, "f", aliases=False)


def test_a_file_is_refused_by_its_size_before_it_is_read(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * 200)
    with pytest.raises(YamlError, match=r"big.yaml: 202 bytes, over the limit of 100"):
        read_yaml(big, max_bytes=100)
    with pytest.raises(YamlError, match="cannot read"):
        read_yaml(tmp_path / "missing.yaml")


def test_every_shipped_yaml_loads_as_the_safe_loader_reads_it() -> None:
    files = sorted((REPO / "datasets").rglob("*.yaml"))
    assert len(files) > 5
    for f in files:
        assert read_yaml(f) == yaml.safe_load(f.read_text()), f
