"""Windows of constant weights: they tile the range, each one constant, each boundary a change,
and the zone's offset changes found to the second."""

from __future__ import annotations

import itertools
from datetime import UTC, datetime, timedelta
from zoneinfo import ZoneInfo

import numpy as np
import pytest

from pipeline.core.errors import UsageError
from pipeline.model import clock
from pipeline.model.costs import CostLookup, Situation, TrainingSettings
from pipeline.model.windows import change_candidates, offset_changes, windows
from pipeline.wiring.shells import train_stage
from tests import lobby_events as le

NY = "America/New_York"
S = 1_000_000_000


@pytest.fixture(scope="module")
def lookup(tmp_path_factory: pytest.TempPathFactory) -> CostLookup:
    dp = le.write_dataset(tmp_path_factory.mktemp("lobby"))
    train_stage(dp, TrainingSettings(min_events=25, seed=0))
    return CostLookup.load(dp.costs)


def weights_at(lookup: CostLookup, t_ns: int, tz: str, arcs: list[int]) -> dict[int, float]:
    when = clock.local_datetime(t_ns, tz)
    return lookup.weights(Situation(when, 35.0), arcs).weights


def test_windows_tile_the_range_and_split_where_the_answer_changes(lookup: CostLookup) -> None:
    arcs = sorted(le.world().arcs)
    # the week of the spring DST change (Sun 2024-03-10 in New York)
    t0 = clock.utc_ns(datetime(2024, 3, 4), NY)
    t1 = clock.utc_ns(datetime(2024, 3, 11), NY)
    wins = windows(lookup, arcs, NY, t0, t1, 35.0)
    assert wins[0].start_ns == t0 and wins[-1].end_ns == t1
    assert all(a.end_ns == b.start_ns for a, b in itertools.pairwise(wins))
    assert 7 < len(wins) < 7 * 96  # the trees split the days, not a 15-minute grid
    for a, b in itertools.pairwise(wins):
        assert a.weights != b.weights  # a boundary is a change ...
        before = weights_at(lookup, b.start_ns - S, NY, arcs)
        assert before == a.weights and weights_at(lookup, b.start_ns, NY, arcs) == b.weights
    rng = np.random.default_rng(1)
    starts = [w.start_ns for w in wins]
    for t in rng.integers(t0, t1, size=300):  # ... and a window holds its weights throughout
        w = wins[int(np.searchsorted(starts, t, side="right")) - 1]
        assert weights_at(lookup, int(t), NY, arcs) == w.weights


def test_lunch_starts_a_window_on_every_weekday(lookup: CostLookup) -> None:
    t0 = clock.utc_ns(datetime(2024, 3, 4), NY)
    wins = windows(lookup, sorted(le.world().arcs), NY, t0, t0 + 7 * 86400 * S, 35.0)
    lobby = [a for a, arc in le.world().arcs.items() if arc.type == "lobby"]
    slow = {
        clock.local_datetime(w.start_ns, NY).date()
        for w in wins
        if max(w.weights[a] for a in lobby) > 1.5
    }
    assert len(slow) >= 5


def test_offset_changes_are_found_to_the_second() -> None:
    for tz, day in ((NY, datetime(2024, 3, 10)), ("Europe/Madrid", datetime(2024, 10, 27))):
        t0 = clock.utc_ns(day - timedelta(days=1), tz)
        (t,) = offset_changes(tz, t0, t0 + 3 * 86400 * S)
        zone = ZoneInfo(tz)
        at = datetime.fromtimestamp(t // S, UTC)
        assert zone.utcoffset(at) != zone.utcoffset(at - timedelta(seconds=1))
    assert offset_changes("UTC", 0, 30 * 86400 * S) == []


def test_the_autumn_day_of_25_hours_is_tiled(lookup: CostLookup) -> None:
    # New York's clock goes back at 02:00 on 2024-11-03: 01:00-02:00 happens twice
    arcs = sorted(le.world().arcs)
    t0 = clock.utc_ns(datetime(2024, 11, 3), NY)
    t1 = clock.utc_ns(datetime(2024, 11, 4), NY)
    assert t1 - t0 == 25 * 3600 * S
    cands = change_candidates(lookup, NY, t0, t1)
    assert cands == sorted(set(cands)) and cands[0] == t0
    wins = windows(lookup, arcs, NY, t0, t1, 35.0)
    starts = [w.start_ns for w in wins]
    for t in range(t0, t1, 600 * S):
        w = wins[int(np.searchsorted(starts, t, side="right")) - 1]
        assert weights_at(lookup, t, NY, arcs) == w.weights


def test_an_empty_range_is_refused(lookup: CostLookup) -> None:
    with pytest.raises(UsageError, match="empty time range"):
        windows(lookup, [1], NY, 10 * S, 10 * S, 35.0)
