"""``train``, ``costs`` and ``plan`` on an s3:// data root (the test S3 server) answer as on the
local root the bucket was copied from."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.interfaces.cli import main
from pipeline.interfaces.commands.root import copy_root

WHEN = ["--when", "2024-03-06T12:15"]


def _out(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(list(args)) == 0
    return capsys.readouterr().out


def test_train_costs_and_plan_on_a_bucket_are_the_local_ones(
    live_dataset: DataPaths, s3_root: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    local = tmp_path / "lobby"
    shutil.copytree(live_dataset.root, local)
    shutil.rmtree(local / "models")  # trained below, on both
    store = Store(s3_root)
    list(copy_root(local, store))
    here = ["--data", str(local)]
    there = ["--data", s3_root]
    trained = _out(capsys, *here, "train", "--min-events", "25")
    assert _out(capsys, *there, "train", "--min-events", "25") == trained
    models = {
        p.relative_to(local).as_posix(): p.read_bytes()
        for p in (local / "models").rglob("*")
        if p.is_file()
    }
    assert {n: store.read_bytes(n) for n in store.list("models")} == models
    for command in (["costs", *WHEN, "--json"], ["costs", *WHEN], ["plan", "O1", "O4", *WHEN]):
        assert _out(capsys, *there, *command) == _out(capsys, *here, *command)


def test_a_command_that_takes_no_bucket_says_so_in_one_line(
    s3_root: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--data", s3_root, "eval"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"sitcost: sitcost eval: takes a local data root, not {s3_root}")


def test_a_bucket_prefix_with_nothing_under_it_is_no_data_root(
    s3_root: str, capsys: pytest.CaptureFixture[str]
) -> None:
    for command in (["costs", *WHEN], ["sql", "select count(*) from events"]):
        assert main(["--data", s3_root + "-typo", *command]) == 2
        err = capsys.readouterr().err
        assert (
            err
            == f"sitcost: {s3_root}-typo: no such data root (nothing under it; --data, or $SITCOST_DATA)\n"
        )
