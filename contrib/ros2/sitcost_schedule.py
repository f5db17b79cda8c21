"""Which window of a sitcost windows.json holds an instant (standard library only).

The sender node (sitcost_windows_node.py) and its tests share this: given the node clock's
time (Unix UTC ns; simulated time when use_sim_time is set), the window to send and the instant
of the next change. Outside the file's range [first start, last end) the windows are reused by
whole local weeks: the same weekday and wall time in the site's zone (a tree's split on the
date then no longer applies; the node logs that it is reusing them).
"""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
WEEK = timedelta(days=7)


def _ns(iso: str) -> int:
    t = datetime.fromisoformat(iso.replace("Z", "+00:00"))
    return ((t - _EPOCH) // timedelta(microseconds=1)) * 1000


@dataclass(frozen=True)
class Schedule:
    """The windows of one windows.json: starts and ends (UTC ns), their requests, the zone."""

    timezone: str
    starts: list[int]
    ends: list[int]
    requests: list[dict[str, Any]]
    service: str

    @classmethod
    def load(cls, path: str | Path) -> Schedule:
        doc = json.loads(Path(path).read_text())
        wins = doc["windows"]
        if not wins:
            raise ValueError(f"{path}: no windows")
        return cls(
            doc["timezone"],
            [_ns(w["start"]) for w in wins],
            [_ns(w["end"]) for w in wins],
            [w["request"] for w in wins],
            doc.get("service", "/route_server/DynamicEdgesScorer/adjust_edges"),
        )

    def folded(self, t_ns: int) -> tuple[int, int]:
        """(instant inside the range standing for ``t_ns``, whole local weeks moved)."""
        if self.starts[0] <= t_ns < self.ends[-1]:
            return t_ns, 0
        zone = ZoneInfo(self.timezone)
        first = (_EPOCH + timedelta(microseconds=self.starts[0] // 1000)).astimezone(zone)
        local = (_EPOCH + timedelta(microseconds=t_ns // 1000)).astimezone(zone)
        weeks = (local.replace(tzinfo=None) - first.replace(tzinfo=None)) // WEEK
        wall = (local.replace(tzinfo=None) - weeks * WEEK).replace(tzinfo=zone)
        back = ((wall.astimezone(UTC) - _EPOCH) // timedelta(microseconds=1)) * 1000
        back += t_ns % 1000
        if not self.starts[0] <= back < self.ends[-1]:  # a range shorter than a week
            raise ValueError(f"{local.isoformat()} falls in no window of the schedule")
        return back, weeks

    def index_at(self, t_ns: int) -> int:
        """The index of the window holding ``t_ns`` (after folding it into the range)."""
        t, _ = self.folded(t_ns)
        return bisect.bisect_right(self.starts, t) - 1

    def seconds_to_next(self, t_ns: int) -> float:
        """Seconds from ``t_ns`` until the window holding it ends."""
        t, _ = self.folded(t_ns)
        return (self.ends[self.index_at(t_ns)] - t) / 1e9
