"""The trace viewer on real traces and bags: the recovered traversals drawn beside the belief."""

from __future__ import annotations

import itertools
import re
from datetime import datetime
from pathlib import Path

import polars as pl
import pytest
from markupsafe import escape

from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world, scan
from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.build import build_report
from pipeline.interfaces.report.pages.traces import covered_ns, lanes, path_gap
from pipeline.interfaces.report.viewer import recovered_events, viewer_traces
from pipeline.model.datasets import RunSpec
from pipeline.stages.simulate_bag import simulate_bag
from pipeline.wiring.run import Settings, process_traces, raw_files


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """Two simulated Nav2 runs on the depot site, as a rosbag2 folder and a bare ROS 2 MCAP."""
    dp = DataPaths(tmp_path_factory.mktemp("bags") / "data")
    for i, (stops, output) in enumerate(((("2", "24"), "rosbag2"), (("24", "2"), "ros2-mcap"))):
        run = RunSpec(f"depot-{i}", "test", "depot", 7 + i, datetime(2024, 3, 26, 10, 0),
                      stops=stops, output=output)  # fmt: skip
        simulate_bag(run, dp.raw, output)
    ran = process_traces(dp, raw_files(dp.raw), Settings(), jobs=1, progress=False)
    assert {m.status for m in ran} == {"ok"}, [m.reason for m in ran]
    return dp


def test_bag_traces_get_pages_with_their_recovered_traversals(
    bags: DataPaths, tmp_path: Path
) -> None:
    build_report(bags, tmp_path)
    world = dataset_world(bags)
    events = scan(bags, "events").filter(pl.col("kind") == "traversal").collect()
    for trace in ("depot-0", "depot-1"):
        page = (tmp_path / f"trace-{trace}.html").read_text()
        mine = events.filter(pl.col("trace") == trace)
        drawn = re.findall(rf'<line [^>]*stroke="{svg_map.RECOVERED}" stroke-width="9"', page)
        assert len(drawn) == mine.height > 0  # every recovered traversal on the map
        assert "A bag has no true path" in page and 'stroke="#222"' not in page
        assert page.count(f'stroke="{svg_map.BELIEVED}"') >= 1  # /amcl_pose's path
        assert "Distance from the recovered traversal" in page
        for arc in mine["arc"].unique().to_list():
            a = world.arcs[arc]
            assert f"arc {arc} ({a.u}-{a.v})" in page  # hover text of its stroke and bar
    index = (tmp_path / "traces.html").read_text()
    assert 'href="trace-depot-0.html"' in index and "recovered traversals" in index


@pytest.mark.skipif(
    "trace_health" not in db.STAGING, reason="the health table lands with branch arc-recovery"
)
def test_recovery_health_is_reported_without_ground_truth(bags: DataPaths, tmp_path: Path) -> None:
    # no recovery.json: a real robot has no truth channel
    build_report(bags, tmp_path, recovery=tmp_path / "recovery.json")
    recovery = (tmp_path / "recovery.html").read_text()
    assert "recovery.json: not computed yet" in recovery
    assert "Recovery health without ground truth" in recovery
    health = db.query(bags, "report_health")
    assert sorted(health["trace"].to_list()) == ["depot-0", "depot-1"]
    for r in health.iter_rows(named=True):
        assert f'<a href="trace-{r["trace"]}.html">{r["trace"]}</a>' in recovery
        page = (tmp_path / f"trace-{r['trace']}.html").read_text()
        verdict = "plausible" if r["plausible"] else r["warning"]
        assert f"<td>recovery</td><td>{escape(verdict)}</td>" in page
        assert f"{r['explained_share']:.0%}" in page


def test_recovered_lanes_never_overlap_and_cover_the_overlap(small_dataset: DataPaths) -> None:
    world = dataset_world(small_dataset)
    traces = scan(small_dataset, "traces").select("trace").collect()["trace"].to_list()
    overlapping = 0
    for trace in sorted(traces):
        events = recovered_events(small_dataset, trace, world)
        lane = lanes(events)
        for k in set(lane):  # within a lane, each traversal ends before the next starts
            mine = [e for e, j in zip(events, lane, strict=True) if j == k]
            assert all(a.exit_ns <= b.entry_ns for a, b in itertools.pairwise(mine))
        twice = covered_ns(events, 2)
        assert (twice > 0) == (max(lane, default=0) > 0)  # a second lane iff time on two arcs
        once = covered_ns(events, 1)
        assert once <= max(e.exit_ns for e in events) - min(e.entry_ns for e in events)
        if twice == 0:  # one after another: the time inside one is the sum of their spans
            assert once == sum(e.exit_ns - e.entry_ns for e in events)
        overlapping += twice > 0
    assert overlapping  # the small traces have some (low-support alternatives)


def test_the_belief_stays_near_the_arcs_recovered_from_it(small_dataset: DataPaths) -> None:
    world = dataset_world(small_dataset)
    views = viewer_traces(small_dataset, world)
    assert views
    for v in views:
        runs = path_gap(v.believed_path, v.believed_ns, v.recovered)
        gaps = [d for run in runs for _, d in run]
        assert gaps and all(d >= 0 for d in gaps)
        # the belief's most likely cell lies on the arc recovered for that time, almost always
        assert sorted(gaps)[len(gaps) // 2] < 0.5
        inside = {t for run in runs for t, _ in run}
        assert all(any(e.entry_ns <= t <= e.exit_ns for e in v.recovered) for t in inside)


def test_the_traces_named_first_get_their_pages_first(small_dataset: DataPaths) -> None:
    world = dataset_world(small_dataset)
    by_id = [v.trace for v in viewer_traces(small_dataset, world)]
    assert by_id == sorted(by_id)
    first = [by_id[-1], by_id[2]]  # as the implausible traces would be named
    got = [v.trace for v in viewer_traces(small_dataset, world, first)]
    assert got == first + [t for t in by_id if t not in first]
