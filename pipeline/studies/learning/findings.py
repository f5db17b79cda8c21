"""The schedule as learned, the paper's findings on the exposition world and its section 6.1
figures beside ours."""

from __future__ import annotations

import statistics
from datetime import date, datetime, timedelta
from typing import Any

import numpy as np

from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.model.costs import CostLookup, Situation, TrainingSettings
from pipeline.model.world import World
from pipeline.stages.train import FittedTree
from pipeline.studies.learning.context import Study
from pipeline.studies.learning.report import Summary

# Haigh & Veloso section 6.1, for the side-by-side table.
_PAPER = {
    "traces": 651,
    "traversals": 306_500,
    "arcs": 331,
    "doors": 116,
    "lobby_arcs": 32,
    "arcs_with_trees": 100,
    "arcs_left_out": 17,
    "events_min": 25,
    "events_mean": 3060,
    "events_max": 15_340,
    "mean_nodes": 6.9,
    "mean_leaves": 3.45,
}
_CLOSE_TO_DEFAULT = 0.25  # |weight - 1| within this counts as "close to default"


def _corridor_weights(
    lookup: CostLookup, world: World, when: datetime, speed_cm_s: float
) -> dict[str, float]:
    """Mean learned weight over each corridor's arcs that have a tree (goal, prior unknown)."""
    w = lookup.weights(Situation(when, speed_cm_s)).weights
    have = set(lookup.tree_arcs())
    by: dict[str, list[float]] = {}
    for arc in world.arcs.values():
        if arc.id in have and arc.type != "door":
            by.setdefault(arc.corridor, []).append(w[arc.id])
    return {c: round(statistics.fmean(v), 4) for c, v in sorted(by.items())}


def corridor_day(
    lookup: CostLookup, world: World, day: date, speed_cm_s: float, every_min: int = 15
) -> list[dict[str, Any]]:
    """Corridor costs through one day (the paper's figure 16), one row per time."""
    rows = []
    for k in range(24 * 60 // every_min):
        when = datetime.combine(day, datetime.min.time()) + timedelta(minutes=every_min * k)
        rows.append(
            {"time": when.strftime("%H:%M"), **_corridor_weights(lookup, world, when, speed_cm_s)}
        )
    return rows


def first_weekday(start: date, weekday: int) -> date:
    """The first date on or after ``start`` with that weekday (0 = Monday)."""
    return start + timedelta(days=(weekday - start.weekday()) % 7)


def _paper_findings(
    lookup: CostLookup, world: World, first_day: date, speed_cm_s: float
) -> dict[str, Any]:
    """The paper's situations and checks, on the first Tuesday/Wednesday of the data."""
    wed, tue = first_weekday(first_day, 2), first_weekday(first_day, 1)
    at_0105 = _corridor_weights(
        lookup,
        world,
        datetime.combine(wed, datetime.min.time()) + timedelta(hours=1, minutes=5),
        speed_cm_s,
    )
    at_0945 = _corridor_weights(
        lookup,
        world,
        datetime.combine(tue, datetime.min.time()) + timedelta(hours=9, minutes=45),
        speed_cm_s,
    )
    day = corridor_day(lookup, world, wed, speed_cm_s)
    out: dict[str, Any] = {
        "wednesday": wed.isoformat(),
        "tuesday": tue.isoformat(),
        "wednesday_0105": at_0105,
        "tuesday_0945": at_0945,
        "wednesday_table": day,
    }
    checks: dict[str, Any] = {}
    if "3" in at_0105 and "3" in at_0945:
        checks["corridor_3_expensive_wed_0105"] = bool(at_0105["3"] > 1.5 * at_0945["3"])
        checks["corridor_3_close_to_default_tue_0945"] = bool(
            abs(at_0945["3"] - 1.0) <= _CLOSE_TO_DEFAULT
        )
    if day and "8" in day[0]:
        checks["corridor_8_always_above_default"] = bool(
            min(r["8"] for r in day) > 1.0 + _CLOSE_TO_DEFAULT
        )
    if day and "2" in day[0]:
        checks["corridor_2_close_to_or_below_default"] = bool(
            max(r["2"] for r in day) <= 1.0 + _CLOSE_TO_DEFAULT
        )
    out["checks"] = checks
    out["close_to_default_means"] = f"|weight - 1| <= {_CLOSE_TO_DEFAULT}"
    return out


def _schedule_findings(
    lookup: CostLookup, world: World, first_day: date, speed_cm_s: float
) -> list[dict[str, Any]]:
    """Per schedule rule: the learned weight of its area inside its window and 6 h away (or, if
    that is inside too, as for an all-day rule, at the same time on a day it does not hold),
    and for a rule of some days only, also at the same time on the next day it does not hold
    (``other_day``: what the day-of-week split learned)."""
    have = set(lookup.tree_arcs())
    out = []
    for rule in world.schedule:
        arcs = [
            a.id
            for a in world.arcs.values()
            if rule.area.contains(a) and a.id in have and a.type != "door"
        ]
        day = next(
            first_day + timedelta(days=d)
            for d in range(7)
            if (first_day + timedelta(days=d)).weekday() in rule.days
        )
        midnight = datetime.combine(day, datetime.min.time())
        inside = midnight + timedelta(seconds=(rule.start_s + rule.end_s) // 2)
        outside = inside + timedelta(hours=6) if inside.hour < 18 else inside - timedelta(hours=6)
        other = next(
            (inside + timedelta(days=d) for d in range(1, 7)
             if (inside + timedelta(days=d)).weekday() not in rule.days),
            None,
        )  # fmt: skip
        if rule.active(outside) and other is not None:
            outside = other
        row: dict[str, Any] = {
            "rule": rule.name,
            "slowdown": rule.slowdown,
            "arcs_with_trees": len(arcs),
        }
        times = [("inside", inside), ("outside", outside)]
        if other is not None:
            times.append(("other_day", other))
        for key, when in times:
            w = lookup.weights(Situation(when, speed_cm_s), arcs).weights if arcs else {}
            row[key] = {
                "when": when.isoformat(timespec="minutes"),
                "mean_weight": round(statistics.fmean(w.values()), 4) if w else None,
            }
        if row["inside"]["mean_weight"] and row["outside"]["mean_weight"]:
            row["ratio"] = round(row["inside"]["mean_weight"] / row["outside"]["mean_weight"], 3)
        out.append(row)
    return out


def dataset_summary(
    dp: DataPaths, world: World, trees: dict[int, FittedTree], settings: TrainingSettings
) -> Summary:
    """The paper's section 6.1 figures and ours."""
    facts = db.query(dp, "dataset_facts")
    counts = db.query(dp, "arc_events", min_events=settings.min_events)
    ev = np.array([f.events for f in trees.values()]) if trees else np.zeros(1)
    ours = {
        "traces": int(facts["traces"][0]),
        "traversals": int(facts["traversals"][0]),
        "traversal_support": int(facts["support"][0]),
        "arcs": len(world.arcs),
        "doors": sum(a.type == "door" for a in world.arcs.values()),
        "lobby_arcs": sum(a.type == "lobby" for a in world.arcs.values()),
        "arcs_with_trees": len(trees),
        "arcs_left_out": int((~counts["kept"]).sum()),
        "events_min": int(ev.min()),
        "events_mean": round(float(ev.mean()), 1),
        "events_max": int(ev.max()),
        "mean_nodes": round(float(np.mean([f.n_nodes for f in trees.values()] or [0])), 2),
        "mean_leaves": round(float(np.mean([f.n_leaves for f in trees.values()] or [0])), 2),
    }
    return {"paper": dict(_PAPER), "ours": ours}


def report_findings(study: Study) -> dict[str, Any]:
    """The schedule's rules as learned, and the paper's checks on the exposition world."""
    lk, w, first, speed = study.lookup, study.world, study.first_day, study.speed_cm_s
    out: dict[str, Any] = {"schedule": _schedule_findings(lk, w, first, speed)}
    if {"2", "3", "8"} <= {a.corridor for a in w.arcs.values()}:
        out["paper"] = _paper_findings(lk, w, first, speed)
    return out
