"""What the ROS 2 sender node sends (contrib/ros2): the window holding the node clock's time,
on the windows.json of `sitcost nav2 windows`, reused by local weeks outside its range; and each
request it sends encodes against the service's definition."""

from __future__ import annotations

import importlib.util
import sys
from datetime import datetime, timedelta
from pathlib import Path
from types import ModuleType

import orjson
import pytest

from pipeline.core.paths import REPO, DataPaths
from pipeline.interfaces.cli import main
from pipeline.interfaces.nav2_srv import decode_request, encode_request
from pipeline.model import clock

S = 1_000_000_000


def schedule_module() -> ModuleType:
    path = REPO / "contrib" / "ros2" / "sitcost_schedule.py"
    spec = importlib.util.spec_from_file_location("sitcost_schedule", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sitcost_schedule"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def windows_json(live_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("contrib") / "w"
    week = ["--from", "2024-03-04T00:00", "--to", "2024-03-11T00:00", "--out", str(out)]
    assert main(["--data", str(live_dataset.root), "nav2", "windows", *week]) == 0
    return out / "windows.json"


def test_the_window_holding_each_instant(windows_json: Path) -> None:
    sched = schedule_module().Schedule.load(windows_json)
    doc = orjson.loads(windows_json.read_bytes())
    assert sched.service == doc["service"] and len(sched.starts) == len(doc["windows"])
    for i, (a, b) in enumerate(zip(sched.starts, sched.ends, strict=True)):
        for t in (a, (a + b) // 2, b - 1):
            assert sched.index_at(t) == i
            assert sched.seconds_to_next(t) == pytest.approx((b - t) / S)
            # what the node sends there: the window's own request, as the service reads it
        req = sched.requests[i]
        assert req == doc["windows"][i]["request"]
        back = decode_request(encode_request(req))
        assert [a["edgeid"] for a in back["adjust_edges"]] == [
            a["edgeid"] for a in req["adjust_edges"]
        ]


def test_later_weeks_reuse_the_windows_at_the_same_local_time(windows_json: Path) -> None:
    sched = schedule_module().Schedule.load(windows_json)
    tz = sched.timezone
    for days in (1, 3, 5, 6):
        for hour in (0, 8, 12, 23):
            wall = datetime(2024, 3, 4) + timedelta(days=days, hours=hour, minutes=17)
            inside = clock.utc_ns(wall, tz)
            for weeks in (1, 2, 30, -1):  # across DST changes: local wall time, not UTC weeks
                later = clock.utc_ns(wall + timedelta(weeks=weeks), tz)
                t, moved = sched.folded(later)
                assert (t, moved) == (inside, weeks)
                assert sched.index_at(later) == sched.index_at(inside)
