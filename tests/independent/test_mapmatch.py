"""The map-matching baseline on the writer's bags: one path of real edges, scored by the scorer."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from tests.independent import graphs, mapmatch
from tests.independent.score import load_truth, score
from tests.independent.write import Job, write_dataset


@pytest.fixture(scope="module")
def crossing_bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mm")
    graph = graphs.resolve("crossing", out / "graphs")
    write_dataset(Job(str(graph), str(out), 7, 2, 7, None, False, 0.5), progress=False)
    return out


def test_the_baseline_recovers_one_path_of_real_edges(crossing_bags: Path) -> None:
    events, edge_arcs = mapmatch.run_dataset(crossing_bags, mapmatch.Params())
    g = graphs.load(crossing_bags / "graph.geojson")
    assert {e.trace for e in events} == {"run-0000", "run-0001"}
    # every event is an edge of the graph (by its undirected key), and each edge has its key
    assert set(edge_arcs) == set(g.edges)
    assert {e.arc for e in events} <= {k for ks in edge_arcs.values() for k in ks}
    for trace in ("run-0000", "run-0001"):
        mine = sorted((e for e in events if e.trace == trace), key=lambda e: e.entry_ns)
        for a, b in itertools.pairwise(mine):
            assert a.exit_ns <= b.entry_ns  # never two edges at once
    fig = score(load_truth(crossing_bags), events, edge_arcs)
    assert fig["true_traversals"] == len(load_truth(crossing_bags))
    assert fig["overlap_s"] == 0.0 and fig["matched"] > 0


def test_tuning_picks_the_best_of_the_grid(
    crossing_bags: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(
        mapmatch, "GRID", {"matcher": ["newsonkrumm"], "sigma": [0.02, 0.25], "beta": [2.0]}
    )
    best, tried = mapmatch.tune(crossing_bags, bags=1)
    assert len(tried) == 2
    top = max(tried, key=lambda f: (round(f["f1"], 4), -f["weight_error_median"]))
    assert best == mapmatch.Params(**top["params"])
