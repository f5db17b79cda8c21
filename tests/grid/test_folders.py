"""The grid's folders: everything under <data root>/grid/env<version>/, versions apart."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.core import paths
from pipeline.grid.env import ENV_VERSION
from pipeline.grid.folders import GRID_REPORT, GridPaths, grid_paths


def test_every_folder_is_under_the_versioned_base(tmp_path: Path) -> None:
    g = grid_paths(tmp_path)
    assert g.base == tmp_path / "grid" / f"env{ENV_VERSION}"
    for p in (g.episodes, g.evaluation("test"), g.tuning, g.learned, g.learned_data,
              g.priors, g.learned_info):  # fmt: skip
        assert p.is_relative_to(g.base)
    assert g.evaluation("test") != g.evaluation("train")
    assert grid_paths(str(tmp_path)) == g


def test_versions_keep_results_apart(tmp_path: Path) -> None:
    old = GridPaths(tmp_path, ENV_VERSION - 1)
    assert old.priors != grid_paths(tmp_path).priors


def test_default_root_is_the_projects(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("SITCOST_DATA", str(tmp_path / "d"))
    assert grid_paths().root == paths.default_root() == tmp_path / "d"
    assert GRID_REPORT == paths.REPORTS / "grid.json"
