"""Atomic writes: the target holds the old bytes or the new ones, never a part, and no temporary
file is left behind."""

from __future__ import annotations

from pathlib import Path

import orjson
import pytest

from pipeline.core.atomic import json_bytes, replacing, write_atomic, write_json


def test_write_atomic_creates_folders_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out.bin"
    write_atomic(target, b"first")
    write_atomic(target, b"second")
    assert target.read_bytes() == b"second"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.bin"]


def test_failed_block_keeps_the_old_file_and_removes_the_temporary(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    write_atomic(target, b"old")
    with pytest.raises(RuntimeError), replacing(target) as tmp:
        tmp.write_bytes(b"half of the new")
        assert tmp.parent == target.parent and tmp.name.startswith(".out.txt.")
        raise RuntimeError("crash mid-write")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_block_that_writes_nothing_leaves_no_file(tmp_path: Path) -> None:
    target = tmp_path / "never.txt"
    with pytest.raises(FileNotFoundError), replacing(target):
        pass  # nothing written: the rename has nothing to move
    assert not target.exists()


def test_json_files_have_one_format(tmp_path: Path) -> None:
    doc = {"b": [1, 2.5], "a": {"z": None, "y": "é"}, 3: True}
    path = tmp_path / "x" / "doc.json"
    write_json(path, doc)
    text = path.read_bytes()
    assert text == json_bytes({"a": {"y": "é", "z": None}, "b": [1, 2.5], 3: True})
    assert text.endswith(b"}\n") and text.startswith(b'{\n  "3": true,\n  "a": {\n    "y"')
    assert orjson.loads(text) == {"3": True, "a": {"y": "é", "z": None}, "b": [1, 2.5]}


def test_json_can_keep_the_documents_key_order() -> None:
    assert json_bytes({"k": 1, "b": 2}, sort_keys=False) == b'{\n  "k": 1,\n  "b": 2\n}\n'
