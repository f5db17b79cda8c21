"""The report over a real trained dataset: every page, its links, no external reference,
byte-identical rebuilds, escaping of data strings, notices for what is not computed yet."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from datetime import date, datetime
from pathlib import Path

import orjson
import polars as pl
import pytest
from mcap.reader import make_reader

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats import compact
from pipeline.formats.catalog import dataset_world
from pipeline.grid.maps import procedural_map
from pipeline.grid.protocol import run_protocol
from pipeline.grid.results import build_report as grid_json
from pipeline.interfaces.report import svg_map
from pipeline.interfaces.report.context import default_situations
from pipeline.interfaces.report.pages.benefit import benefit_page
from pipeline.interfaces.report.pages.grid import grid_page
from pipeline.interfaces.report.viewer import CLOUD_STEPS
from pipeline.model.world import load_world, parse_world
from tests.interfaces.report.conftest import build

PAGES = (
    "index.html",
    "dataset.html",
    "recovery.html",
    "costs.html",
    "day.html",
    "routes.html",
    "weights.html",
    "arcs.html",
    "benefit.html",
    "windows.html",
    "grid.html",
    "traces.html",
)
EVIL = "<script>alert(1)</script>"


def html_files(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.html"))


def test_every_page_is_written_with_an_arc_page_per_tree(
    report_dir: Path, trained_small: DataPaths
) -> None:
    names = {p.name for p in html_files(report_dir)}
    assert set(PAGES) <= names
    trees = {p.name.replace(".json", ".html") for p in trained_small.trees.glob("arc-*.json")}
    assert trees and {n for n in names if n.startswith("arc-")} == trees


def test_routes_by_window_page_is_the_week_that_nav2_windows_writes(
    report_dir: Path, trained_small: DataPaths, tmp_path: Path
) -> None:
    page = (report_dir / "windows.html").read_text()
    found = re.search(r"The week from \w{3} (\d{4}-\d{2}-\d{2}) .*?: (\d+) windows", page)
    assert found, page
    day, n = date.fromisoformat(found[1]), int(found[2])
    end = day.toordinal() + 7
    out = tmp_path / "live"
    subprocess.run(
        [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(trained_small.root),
         "nav2", "windows", "--from", f"{day}T00:00", "--to", f"{date.fromordinal(end)}T00:00",
         "--speed", str(_page_speed(report_dir)), "--out", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    assert len(orjson.loads((out / "windows.json").read_bytes())["windows"]) == n > 1
    assert "route changes in" in page or "No route ever changes" in page


def _page_speed(report_dir: Path) -> float:
    """The mean commanded speed the report prices at (the overview's table)."""
    index = (report_dir / "index.html").read_text()
    cell = re.search(r"mean commanded speed, cm/s</td><td[^>]*>([0-9.]+)<", index)
    assert cell, "the overview names the speed"
    return float(cell[1])


def test_links_resolve_and_nothing_leaves_the_folder(report_dir: Path) -> None:
    for page in html_files(report_dir):
        text = page.read_text()
        assert "<script" not in text.lower()
        for ref in re.findall(r'(?:href|src)="([^"]*)"', text):
            assert not re.match(r"^[a-z]+://", ref) and not ref.startswith("//"), (page, ref)
            if not ref.startswith(("data:", "#")):
                assert (report_dir / ref).is_file(), (page.name, ref)
        # the only URL is the SVG namespace, which is a name, not a request
        assert set(re.findall(r"https?://[^\s\"'<>]+", text)) <= {"http://www.w3.org/2000/svg"}


def test_pages_show_the_figures(report_dir: Path) -> None:
    costs = (report_dir / "costs.html").read_text()
    assert costs.count("<svg") == 2  # two situations side by side
    assert "much more expensive (&gt; 2.5)" in costs and "slightly more expensive" in costs
    routes = (report_dir / "routes.html").read_text()
    assert "default route" in routes and "learned route" in routes
    day = (report_dir / "day.html").read_text()
    assert "corridor lobby" in day and "<circle" in day  # the curve and the events behind it
    arc = (report_dir / "arc-12.html").read_text()
    assert "Pruned tree of arc 12" in arc and "cross-validation" in arc and ">leaf " in arc
    assert "weekday" in arc and "<table>" in arc
    benefit = (report_dir / "benefit.html").read_text()
    assert "not computed yet" not in benefit
    assert "The schedule as learned" in benefit and "lunch crowd" in benefit
    assert "learned_flat" in benefit and "cautious" in benefit and "hour_of_week" in benefit
    assert "95% bootstrap interval" in benefit and "Learning curve" in benefit
    assert "success rate against K" in (report_dir / "grid.html").read_text()
    recovery = (report_dir / "recovery.html").read_text()
    assert "viterbi" in recovery and "naive" in recovery


def test_trace_viewer_pages_draw_the_well_known_messages(
    report_dir: Path, trained_small: DataPaths
) -> None:
    traces = sorted(p.stem for p in trained_small.raw.glob("*.mcap"))
    assert len(traces) == 6  # fewer than VIEWER_TRACES: every trace gets a page
    names = {p.name for p in html_files(report_dir) if p.name.startswith("trace-")}
    assert names == {f"trace-{t}.html" for t in traces}
    index = (report_dir / "traces.html").read_text()
    assert all(f'href="trace-{t}.html"' in index for t in traces)
    with open(trained_small.raw / f"{traces[0]}.mcap", "rb") as f:
        truth = [
            orjson.loads(m.data)["pose"]["position"]
            for _, _, m in make_reader(f).iter_messages(topics=["/viz/truth_pose"])
        ]
    page = (report_dir / f"trace-{traces[0]}.html").read_text()
    assert page.count("<svg") == 3 and "America/New_York" in page  # map, timeline, distance
    assert len(re.findall(r"<text [^>]*>belief at step ", page)) == CLOUD_STEPS  # the legend
    true_path = re.search(r'<polyline points="([^"]+)" fill="none" stroke="#222"', page)
    assert true_path is not None
    assert len(true_path.group(1).split()) == len(truth)  # one vertex per step of the truth
    lobby = re.findall(r'<line [^>]*stroke="(#[0-9a-f]{6})"[^>]*><title>arc-12 ', page)
    assert lobby == ["#9467bd"]  # a lobby arc in its SceneUpdate colour (no lookup: by type)
    events = tables.read_partition("events", trained_small.events, traces[0])
    drawn = re.findall(rf'<line [^>]*stroke="{svg_map.RECOVERED}" stroke-width="9"', page)
    assert len(drawn) == events.filter(pl.col("kind") == "traversal").height > 0


def test_report_does_not_depend_on_the_machine_time_zone(
    trained_small: DataPaths, json_reports: dict[str, Path], report_dir: Path, tmp_path: Path
) -> None:
    # the report's first day and situations come from the site's zone, never the machine's:
    # built under a zone 14 h east of UTC, every page is the same bytes
    code = (
        "import sys; from pathlib import Path; "
        "from pipeline.core.paths import DataPaths; "
        "from pipeline.interfaces.report.build import build_report; "
        "build_report(DataPaths(Path(sys.argv[1])), Path(sys.argv[2]), recovery=Path(sys.argv[3]), "
        "learning=Path(sys.argv[4]), grid=Path(sys.argv[5])); "
        "from pipeline.interfaces.report.context import dataset_speed_and_day, report_connection; "
        "from pipeline.formats.catalog import dataset_world; "
        "dp = DataPaths(Path(sys.argv[1])); "
        "print(dataset_speed_and_day(report_connection(dp), dataset_world(dp).timezone)[1])"
    )
    args = [str(trained_small.root), str(tmp_path)]
    args += [str(json_reports[k]) for k in ("recovery", "learning", "grid")]
    env = {**os.environ, "TZ": "Pacific/Kiritimati"}
    done = subprocess.run(
        [sys.executable, "-c", code, *args], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    # the first run starts on Tuesday 5 March 2024, 12:37 in New York: Wednesday in Kiritimati
    assert done.stdout.strip() == "2024-03-05"
    for page in html_files(report_dir):
        assert (tmp_path / page.name).read_bytes() == page.read_bytes(), page.name


def test_lunch_makes_the_lobby_expensive_on_the_map(report_dir: Path) -> None:
    # the lobby events are four times as slow at weekday lunch: the first situation (weekday
    # 12:15) draws lobby arcs in the "much more expensive" colour, the 09:45 one does not.
    costs = (report_dir / "costs.html").read_text()
    first, second = costs.split("<svg")[1:3]
    red = 'stroke="#c0262d"'
    assert first.count(red) > second.count(red)


def test_rebuild_is_byte_identical(
    trained_small: DataPaths, json_reports: dict[str, Path], report_dir: Path, tmp_path: Path
) -> None:
    build(trained_small, tmp_path, json_reports)
    for page in html_files(report_dir):
        assert (tmp_path / page.name).read_bytes() == page.read_bytes(), page.name


def test_missing_reports_get_a_notice_not_a_failure(
    trained_small: DataPaths, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    build(trained_small, out, tmp_path / "none.json")
    assert "make eval" in (out / "recovery.html").read_text()
    assert "not computed yet" in (out / "benefit.html").read_text()
    assert "make grid-study" in (out / "grid.html").read_text()
    other = tmp_path / "other.json"
    other.write_bytes(orjson.dumps({"paper": {"viterbi": {}}}))
    build(trained_small, out, other)
    assert "no figures for dataset" in (out / "recovery.html").read_text()


def test_the_benefit_page_says_when_there_is_no_gain_to_share(
    trained_small: DataPaths, json_reports: dict[str, Path], tmp_path: Path
) -> None:
    """The real study's figures, once as computed and once with the simulated gain made as
    unresolved as the depot's (its oracle saves 0.01 s per task)."""
    doc = orjson.loads(json_reports["learning"].read_bytes())
    (entry,) = doc.values()
    sim = entry["planning_benefit"]["simulation"]
    files = {k: v for k, v in json_reports.items() if k != "learning"}
    for resolved in (True, False):
        sim["oracle_gain"] = {"seconds": 0.01, "ci95": [-2.4, 2.5], "of_trip": 1e-4}
        sim["oracle_gain"] |= {"resolved": resolved}
        out, learning = tmp_path / str(resolved), tmp_path / f"{resolved}.json"
        learning.write_bytes(orjson.dumps(doc))
        build(trained_small, out, {**files, "learning": learning})
        benefit = (out / "benefit.html").read_text()
        assert "The oracle&#39;s gain over default costs" in benefit
        assert "0.01 [-2.40, 2.50] (0.01% of a trip) simulated" in benefit
        assert ("No situation-dependent gain to share (simulated" in benefit) is not resolved


def test_the_benefit_page_plots_seconds_saved_and_says_when_no_route_changes(
    json_reports: dict[str, Path],
) -> None:
    """The real study's figures as computed; with the learned lookup routing as default costs
    on every task (the depot's case); and as an older learning.json without intervals."""
    doc = orjson.loads(json_reports["learning"].read_bytes())
    (entry,) = doc.values()
    pb = entry["planning_benefit"]
    planners = [r["planner"] for r in pb["simulation"]["rows"] if r["planner"] != "default"]

    def chart_of(page: str) -> str:
        chart = page[page.index("Seconds saved per task against default costs") :]
        return chart[: chart.index("</svg>")]

    page = benefit_page(entry, "", json_reports["learning"])
    marks = re.findall(r"<circle [^>]*><title>([^<]*)</title>", chart_of(page))
    assert len(marks) == 3 * len(planners)  # simulated, adjusted, true model per planner
    learned = next(r for r in pb["true_model"]["rows"] if r["planner"] == "learned")
    lo, hi = learned["saved"]["ci95"]
    want = (
        f"under the true model, learned: {learned['saved']['seconds']:.2f} s [{lo:.2f}, {hi:.2f}]"
    )
    assert want in marks
    assert "plans the same route as default costs on every task" not in page
    for key in ("simulation", "simulation_adjusted", "true_model"):
        pb[key]["rerouted"]["learned"] = 0
    page = benefit_page(entry, "", json_reports["learning"])
    assert "plans the same route as default costs on every task" in page
    assert "same routes as default" in page
    for key in ("simulation", "simulation_adjusted", "true_model"):
        del pb[key]["rerouted"]
        for r in pb[key]["rows"]:
            del r["saved"]
    page = benefit_page(entry, "", json_reports["learning"])
    assert "has no intervals (rerun make learning): points only" in page
    assert len(re.findall(r"<circle ", chart_of(page))) == 3 * len(planners)


def test_stale_arc_pages_are_removed(trained_small: DataPaths, tmp_path: Path) -> None:
    (tmp_path / "arc-9999.html").write_text("old")
    build(trained_small, tmp_path, tmp_path / "x")
    assert not (tmp_path / "arc-9999.html").exists()


@pytest.fixture
def evil_dataset(trained_small: DataPaths, tmp_path: Path) -> DataPaths:
    """The trained dataset with a node id, a corridor name, the world's description, a reject
    reason and a file name that are markup."""
    root = tmp_path / "evil"
    shutil.copytree(trained_small.root, root)
    dp = DataPaths(root)
    for world in dp.worlds.glob("*.yaml"):
        text = re.sub(r"\bO1\b", f"'{EVIL}'", world.read_text())
        text = re.sub(r"corridor: A\b", f"corridor: '{EVIL}'", text)
        text = re.sub(r"(?m)^description: .*$", f"description: '{EVIL} & co'", text)
        # worlds are content-addressed: the changed world is stored under its own hash, and
        # the traces point at it
        new = parse_world(text).hash
        (dp.worlds / f"{new}.yaml").write_text(text)
        world.unlink()
        for part in dp.traces.glob("trace=*"):
            trace = part.name.removeprefix("trace=")
            row = tables.read_partition("traces", dp.traces, trace)
            row = row.with_columns(
                pl.when(pl.col("world_hash") == world.stem)
                .then(pl.lit(new))
                .otherwise(pl.col("world_hash"))
                .alias("world_hash")
            )
            tables.write_partition("traces", dp.traces, trace, row)
    reject = pl.DataFrame(
        {
            "file": [f"{EVIL}.mcap"],
            "stage": ["ingest"],
            "reason": [f"bad <b>header</b> {EVIL}"],
            "partial": [False],
        }
    )
    tables.write_partition("rejects", dp.rejects, "evil", reject)
    compact.compact(dp)
    return dp


def test_strings_from_logs_and_world_files_are_escaped(
    evil_dataset: DataPaths, tmp_path: Path
) -> None:
    out = tmp_path / "report"
    build(evil_dataset, out, tmp_path / "x")
    escaped = "&lt;script&gt;alert(1)&lt;/script&gt;"
    dataset = (out / "dataset.html").read_text()
    assert f"{escaped}.mcap" in dataset and "bad &lt;b&gt;header&lt;/b&gt;" in dataset
    assert escaped in (out / "costs.html").read_text()  # the node label on the map
    assert f"{escaped} &amp; co" in (out / "index.html").read_text()
    # every page that shows the node or the corridor: the lists, the tables, the arc pages
    world = dataset_world(evil_dataset)
    touched = {f"arc-{a.id}.html" for a in world.arcs.values() if EVIL in (a.u, a.v, a.corridor)}
    shown = {p.name for p in html_files(out) if escaped in p.read_text()}
    arc_pages = {p.name for p in html_files(out) if p.name.startswith("arc-")}
    assert {"index.html", "dataset.html", "costs.html", "arcs.html"} <= shown
    assert touched & arc_pages and touched & arc_pages <= shown
    for page in html_files(out):
        assert "<script" not in page.read_text().lower(), page.name


def test_default_situations_follow_the_schedule() -> None:
    monday = date(2024, 3, 4)
    busy, calm = default_situations(load_world("wean-lobby"), monday)
    assert busy.weekday() < 5 and (busy.hour, busy.minute) == (12, 15)
    assert calm.date() == busy.date() and (calm.hour, calm.minute) == (9, 45)
    wed, tue = default_situations(load_world("exposition"), monday)
    assert wed == datetime(2024, 3, 6, 1, 5) and tue == datetime(2024, 3, 5, 9, 45)


def test_grid_page_shows_the_published_rows_and_the_checks(tmp_path: Path) -> None:
    maps = [procedural_map(24, 24, 0.2, seed=s) for s in range(2)]
    out = tmp_path / "test"
    run_protocol(maps, [0, 1], [0, 25], ["astar", "sastar-study", "observant"], out, progress=None)
    env = {
        "env_version": 2,
        "blocked_cells": {
            "k": 100,
            "ever_blocked_share_of_free_cells": 0.883,
            "blocked_at_one_moment_share_of_free_cells": 0.371,
        },
    }
    ablations = tmp_path / "ablations"
    run_protocol(maps, [0, 1], [0], ["obs-wait"], ablations, progress=None)
    (tmp_path / "tune").mkdir()
    (tmp_path / "tune" / "t1.txt").write_text(
        "{'doubt': 2}  success 0.500  steps 100.0  per K 1.000 0.000\n"
        "best: {'planner': 'sastar-costed', 'doubt': 2.0}\n1 configs x 20 maps x 10 seeds x [0]: 9 s\n"
    )
    bench = tmp_path / "bench.json"
    bench.write_bytes(orjson.dumps({"command": "bench/bench_grid.py", "planners": {
        "observant": {"episodes": 3, "decisions": 300, "decisions_per_s": 12345.0}}}))  # fmt: skip
    doc = grid_json(
        {"test": out, "ablations": ablations, "train": tmp_path / "none"}, tmp_path / "tune",
        tmp_path / "none.json", None, "observant", env, bench=bench,
    )  # fmt: skip
    html = grid_page(orjson.loads(orjson.dumps(doc)), "", tmp_path / "grid.json")
    assert "Environment version 2" in html and "88.3%" in html and "37.1%" in html
    assert "study-A*" in html and "study-policy" in html  # the published rows, drawn and listed
    assert "published planner rows" in html and "learned policy" in html
    # both of the study's Table 1 planner rows, each beside the planner that reproduces it
    assert "<td>astar</td><td>A*</td>" in html and "<td>sastar-study</td><td>SA*</td>" in html
    assert "the ablations on the test maps" in html and "obs-wait" in html
    assert "training maps" not in html.split("Parameter choice")[0]  # no episodes, no section
    assert "observant uses {&#39;doubt&#39;: 2.0}: the same" in html  # the search's best
    assert "Decisions per second" in html and "12,345" in html


# ------------------------------------------------------------------ issue 27: an s3:// root
def test_the_report_of_a_bucket_is_the_report_of_its_local_root(
    trained_small: DataPaths,
    json_reports: dict[str, Path],
    report_dir: Path,
    s3_root: str,
    tmp_path: Path,
) -> None:
    from pipeline.core.store import Store
    from pipeline.interfaces.commands.root import copy_root
    from pipeline.interfaces.report.build import build_report

    store = Store(s3_root)
    list(copy_root(trained_small.root, store))
    out = tmp_path / "html"
    build_report(
        store,
        out,
        recovery=json_reports["recovery"],
        learning=json_reports["learning"],
        grid=json_reports["grid"],
        key=trained_small.root.name,
    )
    want = {p.name: p.read_bytes() for p in report_dir.iterdir()}
    got = {p.name: p.read_bytes() for p in out.iterdir()}
    assert any(n.startswith("trace-") for n in got)  # the viewer fetched raw traces
    # the one difference: the overview names the data root, a folder or the bucket's URL
    index = got["index.html"].replace(s3_root.encode(), str(trained_small.root).encode())
    assert {**got, "index.html": index} == want
