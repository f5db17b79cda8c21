"""When edges are slow: rules in the site's local time (an IANA zone), and when runs start.

A rule slows every traversal of its edges (both directions) that enters while the rule is
active: local day of week in ``days`` and local time of day in [from, to). A recipe is YAML::

    timezone: America/New_York
    start: 2026-10-27          # first local day; America/New_York leaves DST on 2026-11-01
    hours: ["07:00", "19:00"]  # runs start inside these local hours
    rules:
      - {name: cleaning, chain: 4, days: [tue, thu], from: "14:00", to: "16:00", slowdown: 3.0}
      - {name: lunch, chain: 3, days: weekdays, from: "12:00", to: "13:00", slowdown: 2.5}

``edges: [ids]`` names a rule's edges; ``chain: N`` picks N consecutive edges of a busy shortest
path, deterministically, away from the other rules' edges.
"""

from __future__ import annotations

import datetime as dt
import heapq
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import numpy as np
import yaml

from tests.independent.graphs import Edge, Graph

DAYS = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")
DAY_SETS = {"all": DAYS, "weekdays": DAYS[:5], "weekend": DAYS[5:]}
DEFAULT_RECIPE: dict[str, Any] = {
    "timezone": "America/New_York",
    "start": "2026-10-27",
    "hours": ["07:00", "19:00"],
    "rules": [
        {
            "name": "cleaning",
            "chain": 4,
            "days": ["tue", "thu"],
            "from": "14:00",
            "to": "16:00",
            "slowdown": 3.0,
        },
        {
            "name": "lunch",
            "chain": 3,
            "days": "weekdays",
            "from": "12:00",
            "to": "13:00",
            "slowdown": 2.5,
        },
    ],
}


@dataclass(frozen=True)
class Rule:
    name: str
    edges: frozenset[int]  # nav2 edge ids, both directions
    days: frozenset[int]  # 0 = Monday
    start_s: int  # local seconds since midnight
    end_s: int
    slowdown: float


@dataclass(frozen=True)
class Schedule:
    timezone: str
    start: dt.date
    hours: tuple[int, int]  # local seconds since midnight
    rules: tuple[Rule, ...]

    def slowdown(self, edge: int, t_ns: int) -> tuple[float, str]:
        """The slowdown factor and rule name of a traversal of ``edge`` entering at UTC ``t_ns``."""
        local = dt.datetime.fromtimestamp(t_ns / 1e9, tz=ZoneInfo(self.timezone))
        sod = local.hour * 3600 + local.minute * 60 + local.second
        for r in self.rules:
            if edge in r.edges and local.weekday() in r.days and r.start_s <= sod < r.end_s:
                return r.slowdown, r.name
        return 1.0, ""

    def run_starts(self, runs: int, days: int, rng: np.random.Generator) -> list[int]:
        """UTC ns of ``runs`` run starts spread over ``days`` local days inside the hours, sorted."""
        tz = ZoneInfo(self.timezone)
        day = rng.integers(0, days, size=runs)
        sod = rng.uniform(self.hours[0], self.hours[1], size=runs)
        out = []
        for d, s in zip(day, sod, strict=True):
            date = self.start + dt.timedelta(days=int(d))
            midnight = dt.datetime(date.year, date.month, date.day, tzinfo=tz)
            # wall-clock seconds after local midnight, across a DST change as the clock reads
            h, rem = divmod(int(s), 3600)
            local = midnight.replace(hour=h, minute=rem // 60, second=rem % 60)
            out.append(int(local.timestamp()) * 1_000_000_000 + int((s % 1) * 1e9))
        return sorted(out)


def _clock(text: str) -> int:
    h, m = str(text).split(":")
    return int(h) * 3600 + int(m) * 60


def _days(spec: Any) -> frozenset[int]:
    names = DAY_SETS[spec] if isinstance(spec, str) else spec
    return frozenset(DAYS.index(str(d).lower()[:3]) for d in names)


def load(path: Path | None, graph: Graph) -> Schedule:
    """A schedule from a recipe file (None: the default recipe) on ``graph``."""
    recipe = DEFAULT_RECIPE if path is None else yaml.safe_load(Path(path).read_text())
    return build(recipe, graph)


def build(recipe: dict[str, Any], graph: Graph) -> Schedule:
    rules: list[Rule] = []
    taken: set[int] = set()
    for r in recipe.get("rules", []):
        if "edges" in r:
            ids = {int(e) for e in r["edges"]}
        else:
            ids = set(busy_chain(graph, int(r["chain"]), taken))
        both = set(ids)
        for e in ids:
            rev = graph.reverse_of(graph.edges[e])
            if rev is not None:
                both.add(rev.id)
        taken |= both
        rules.append(
            Rule(
                str(r["name"]),
                frozenset(both),
                _days(r.get("days", "all")),
                _clock(r.get("from", "00:00")),
                _clock(r.get("to", "24:00")),
                float(r["slowdown"]),
            )
        )
    hours = recipe.get("hours", ["07:00", "19:00"])
    start = recipe.get("start", DEFAULT_RECIPE["start"])
    start = start if isinstance(start, dt.date) else dt.date.fromisoformat(str(start))
    return Schedule(
        str(recipe.get("timezone", DEFAULT_RECIPE["timezone"])),
        start,
        (_clock(hours[0]), _clock(hours[1])),
        tuple(rules),
    )


def shortest_paths(graph: Graph, source: int) -> dict[int, list[Edge]]:
    """Dijkstra by length from ``source``: node -> the edges of its shortest path (ties by id)."""
    out = graph.out_edges()
    best: dict[int, float] = {source: 0.0}
    via: dict[int, Edge] = {}
    heap: list[tuple[float, int]] = [(0.0, source)]
    while heap:
        d, n = heapq.heappop(heap)
        if d > best[n]:
            continue
        for e in out[n]:
            nd = d + e.length_m
            if nd < best.get(e.end, float("inf")) - 1e-9:
                best[e.end], via[e.end] = nd, e
                heapq.heappush(heap, (nd, e.end))
    paths: dict[int, list[Edge]] = {}
    for n in best:
        path: list[Edge] = []
        m = n
        while m != source:
            path.append(via[m])
            m = via[m].start
        paths[n] = path[::-1]
    return paths


def busy_chain(graph: Graph, n: int, avoid: set[int]) -> list[int]:
    """``n`` consecutive edges of some shortest path, the window most used by all shortest
    paths, none in ``avoid``; on a graph too small for ``n``, the longest such chain there is
    (none at all: empty)."""
    usage: dict[int, int] = {}
    every = [p for s in sorted(graph.nodes) for p in shortest_paths(graph, s).values()]
    for p in every:
        for e in p:
            usage[e.id] = usage.get(e.id, 0) + 1
    for m in range(n, 0, -1):
        best: tuple[int, list[int]] = (-1, [])
        for p in every:
            for i in range(len(p) - m + 1):
                ids = [e.id for e in p[i : i + m]]
                if avoid.intersection(ids):
                    continue
                score = sum(usage[e] for e in ids)
                if score > best[0] or (score == best[0] and ids < best[1]):
                    best = (score, ids)
        if best[1]:
            return best[1]
    return []
