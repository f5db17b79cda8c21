"""What every page builder reads (:class:`Context`: the dataset, its world, the lookup, one
connection) and the loading behind it: SQL on one thread, JSON reports, the situations drawn."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import date, datetime, time, timedelta
from pathlib import Path
from typing import Any

import duckdb
import orjson
import polars as pl
from markupsafe import Markup

from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.interfaces.report.render import missing, notice
from pipeline.model.clock import DEFAULT_ZONE, local_datetime
from pipeline.model.costs import CostLookup, Situation
from pipeline.model.world import World
from pipeline.studies.learning.findings import first_weekday


@dataclass(frozen=True)
class Context:
    """What every page builder reads: the dataset, its world, the lookup, one connection."""

    dp: DataPaths | Store
    con: duckdb.DuckDBPyConnection
    world: World
    lookup: CostLookup | None
    speed_cm_s: float
    first_day: date
    situations: tuple[datetime, ...]
    weights_at: dict[datetime, dict[int, float | None]] = field(default_factory=dict)


def report_connection(dp: DataPaths | Store) -> duckdb.DuckDBPyConnection:
    """The dataset's views (pipeline.formats.db.connect) on one thread, so float sums add in one order."""
    con = db.connect(dp)
    con.execute("set threads = 1")
    return con


def run(con: duckdb.DuckDBPyConnection, name: str, **params: Any) -> pl.DataFrame:
    """Run ``sql/<name>.sql`` on an open connection with ``params`` bound as ``$name``."""
    out: pl.DataFrame = con.sql(db.sql_text(name), params=params or None).pl()
    return out


def read_json(path: Path) -> tuple[dict[str, Any] | None, str]:
    """A JSON report as a dict, or (None, why not): missing, unreadable or not an object."""
    if not path.is_file():
        return None, "missing"
    try:
        doc = orjson.loads(path.read_bytes())
    except (OSError, orjson.JSONDecodeError) as exc:
        return None, f"{path}: not readable JSON ({exc})"
    if not isinstance(doc, dict):
        return None, f"{path}: not a JSON object"
    return doc, ""


def dataset_entry(
    doc: dict[str, Any] | None, why: str, key: str, marker: str, path: Path
) -> tuple[dict[str, Any] | None, str]:
    """The figures of one dataset in a report file keyed by dataset (``sitcost eval --key``).

    A file that is one dataset's report itself (it has the ``marker`` key) is taken whole.
    """
    if doc is None:
        return None, why
    if marker in doc:
        return doc, ""
    entry = doc.get(key)
    if isinstance(entry, dict):
        return entry, ""
    keys = ", ".join(sorted(map(str, doc))) or "none"
    return None, f"{path}: no figures for dataset {key!r} (it has: {keys})"


def json_notice(path: Path, why: str, how: str) -> Markup:
    """The notice for a JSON report that is missing, unreadable or without this dataset."""
    if why == "missing":
        return missing(f"{path.name}", how)
    return notice(why, how)


def default_situations(world: World, first_day: date) -> tuple[datetime, ...]:
    """The situations drawn side by side, on days of the data's first week.

    The exposition world: the paper's Wednesday 01:05 and Tuesday 09:45. Any other world: the
    strongest rule of its schedule 45 minutes after it starts (wean-lobby: a weekday 12:15),
    and the same day at 09:45 (or, if a rule is in force then, 05:00).
    """
    if world.name == "exposition":
        return (
            datetime.combine(first_weekday(first_day, 2), time(1, 5)),
            datetime.combine(first_weekday(first_day, 1), time(9, 45)),
        )
    if not world.schedule:
        day = first_weekday(first_day, 2)
        return (datetime.combine(day, time(12, 15)), datetime.combine(day, time(9, 45)))
    rule = max(world.schedule, key=lambda r: (r.slowdown, -r.start_s, r.name))
    day = first_weekday(first_day, rule.days[len(rule.days) // 2])
    at = rule.start_s + min(45 * 60, (rule.end_s - rule.start_s) // 2)
    busy = datetime.combine(day, time()) + timedelta(seconds=at)
    calm = datetime.combine(day, time(9, 45))
    if any(r.active(calm) for r in world.schedule):
        calm = datetime.combine(day, time(5, 0))
    return busy, calm


def situation_label(when: datetime) -> str:
    """A situation as the paper names it: 'Wednesday 2024-03-06 01:05'."""
    return when.strftime("%A %Y-%m-%d %H:%M")


def arc_weights(ctx: Context, when: datetime) -> dict[int, float | None]:
    """Learned weight of every arc of the world at ``when`` (None: the lookup has no rows)."""
    if when not in ctx.weights_at:
        arcs = sorted(ctx.world.arcs)
        if ctx.lookup is None:
            ctx.weights_at[when] = dict.fromkeys(arcs)
        else:
            got = ctx.lookup.weights(Situation(when, ctx.speed_cm_s), arcs)
            no_tree = set(got.no_tree)
            ctx.weights_at[when] = {a: None if a in no_tree else got.weights[a] for a in arcs}
    return ctx.weights_at[when]


def tree_arc_ids(ctx: Context) -> set[int]:
    return set(ctx.lookup.tree_arcs()) if ctx.lookup is not None else set()


def num_or_none(v: object) -> object:
    return v if isinstance(v, int | float) and not isinstance(v, bool) else None


def load_trees(dp: DataPaths | Store) -> dict[int, dict[str, Any]]:
    """Every tree file (models/trees/arc-<id>.json) by arc id."""
    out: dict[int, dict[str, Any]] = {}
    for data in _tree_files(dp):
        doc = orjson.loads(data)
        out[int(doc["arc"])] = doc
    return dict(sorted(out.items()))


def _tree_files(dp: DataPaths | Store) -> list[bytes]:
    if isinstance(dp, Store):
        names = [n for n in dp.list("models/trees") if n.rsplit("/", 1)[-1].startswith("arc-")]
        return [dp.read_bytes(n) for n in names if n.endswith(".json")]
    return (
        [p.read_bytes() for p in sorted(dp.trees.glob("arc-*.json"))] if dp.trees.is_dir() else []
    )


def root_name(dp: DataPaths | Store) -> str:
    """The data root as the report names it: its folder, or its URL."""
    return dp.url if isinstance(dp, Store) else str(dp.root)


def root_key(dp: DataPaths | Store) -> str:
    """The data root's last name: its key in the JSON reports by default."""
    return dp.url.rsplit("/", 1)[-1] if isinstance(dp, Store) else dp.root.name


def dataset_speed_and_day(
    con: duckdb.DuckDBPyConnection, tz: str = DEFAULT_ZONE
) -> tuple[float, date]:
    """The robots' mean commanded speed (cm/s) and the first local day (zone ``tz``) of the data.

    The day never depends on the zone of the machine building the report.
    """
    facts = run(con, "dataset_facts")
    speed = facts["mean_speed_cm_s"][0]
    first = facts["first_ns"][0]
    day = local_datetime(int(first), tz).date() if first is not None else date(2024, 3, 4)
    return (float(speed) if speed is not None else 35.0), day


def open_context(
    dp: DataPaths | Store,
    con: duckdb.DuckDBPyConnection,
    world: str | None = None,
    situations: Sequence[datetime] | None = None,
) -> Context:
    """The context of the dataset at ``dp`` over an open connection: its world (``world``: which,
    if the dataset has several), lookup (None before training), speed, first day and the
    situations drawn (default: :func:`default_situations`)."""
    w = dataset_world(dp, world)
    speed, first_day = dataset_speed_and_day(con, w.timezone)
    if isinstance(dp, Store):
        lookup = CostLookup.load_store(dp, db.COSTS) if dp.exists(db.COSTS) else None
    else:
        lookup = CostLookup.load(dp.costs) if dp.costs.is_file() else None
    sits = tuple(situations) if situations else default_situations(w, first_day)
    return Context(dp, con, w, lookup, speed, first_day, sits)


def health_rows(ctx: Context) -> pl.DataFrame | None:
    """Each recovered trace's health without ground truth (sql/report_health.sql), or None
    where the dataset's views have no ``trace_health`` (pipeline.formats.db.STAGING)."""
    if "trace_health" not in db.STAGING:
        return None
    return run(ctx.con, "report_health")
