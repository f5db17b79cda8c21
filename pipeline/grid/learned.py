"""Learned per-cell blockage priors for the grid planners: this project's method carried to the grid.

Earlier episodes on a map are recorded as MCAP execution traces (``pipeline.grid.tracing``), go
through the project's log pipeline (``pipeline.wiring.run.process_traces``: ingest into the steps and
beliefs tables of a data root), and ``sql/grid_blockage.sql`` counts per (map, K, cell) how often
the cell was seen and seen blocked. The situation is (map, K), as the trace's ``extra`` features
carry them; the cost is per cell. ``priors_table`` turns the counts into one prior per cell:

- ``PRIOR_WALL`` where the map's traces (all K together) saw the cell at least
  ``WALL_MIN_SEEN`` times in at least ``WALL_MIN_TRACES`` traces and never free;
- otherwise, for a cell seen free in some trace of the map, its blockage rate seen at this K
  (at any K when not seen at this one);
- ``PRIOR_NONE`` for cells never seen.

The learning episodes use seeds from ``LEARNING_SEED0`` on, disjoint from the evaluation seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import paths
from pipeline.core.atomic import replacing
from pipeline.core.errors import SitcostError
from pipeline.core.paths import DataPaths
from pipeline.core.workers import parallel_map
from pipeline.formats import db
from pipeline.grid.costed import PRIOR_NONE, PRIOR_WALL
from pipeline.grid.env import Instance
from pipeline.grid.maps import GridMap
from pipeline.grid.priors import PRIORS_SCHEMA, priors_file
from pipeline.grid.tracing import record_episode, trace_name
from pipeline.wiring.run import Settings, process_traces

BLOCKAGE_SQL = paths.SQL / "grid_blockage.sql"
LEARNING_SEED0 = 10_000
WALL_MIN_SEEN = 8
WALL_MIN_TRACES = 2
LEARNING_PLANNER = "observant"


def record_trace(instance: Instance, planner: str, raw_dir: Path) -> Path:
    """Play one episode and write it as ``<raw_dir>/<trace_name>.mcap`` (tracing.record_episode)."""
    return record_episode(instance, planner, raw_dir)


_MAPS: dict[str, GridMap] = {}


def _init(maps: dict[str, GridMap]) -> None:
    _MAPS.update(maps)


def _record(args: tuple[str, int, int, str, Path]) -> Path:
    name, seed, k, planner, raw_dir = args
    return record_trace(Instance(_MAPS[name], seed, k), planner, raw_dir)


def learning_traces(
    maps: Sequence[GridMap],
    seeds: Sequence[int],
    ks: Sequence[int],
    raw_dir: Path,
    planner: str = LEARNING_PLANNER,
    jobs: int = 1,
) -> list[Path]:
    """The traces of maps x seeds x ks under ``raw_dir``, recording those not there yet."""
    if min(seeds) < LEARNING_SEED0:
        raise SitcostError(f"learning seeds must be >= {LEARNING_SEED0} (disjoint from evaluation)")
    raw_dir.mkdir(parents=True, exist_ok=True)
    todo: list[tuple[str, int, int, str, Path]] = []
    have: list[Path] = []
    for m in maps:
        for k in ks:
            for s in seeds:
                path = raw_dir / f"{trace_name(Instance(m, s, k), planner)}.mcap"
                if path.exists():
                    have.append(path)
                else:
                    todo.append((m.name, s, k, planner, raw_dir))
    by_name = {m.name: m for m in maps}
    made = list(
        parallel_map(_record, todo, jobs, initializer=_init, initargs=(by_name,), chunksize=4)
    )
    return sorted([*have, *made])


def blockage_counts(dp: DataPaths, maps: Sequence[GridMap]) -> pl.DataFrame:
    """``sql/grid_blockage.sql`` over the steps and beliefs views of data root ``dp``."""
    sizes = pa.table({
        "name": [m.name for m in maps],
        "height": [m.shape[0] for m in maps],
        "width": [m.shape[1] for m in maps],
    })  # fmt: skip
    con = db.connect(dp)  # the compacted layer, as every other reader
    try:
        con.register("map_sizes", sizes)
        counts: pl.DataFrame = con.sql(BLOCKAGE_SQL.read_text(encoding="utf-8")).pl()
        return counts
    finally:
        con.close()


def priors_table(counts: pl.DataFrame, wall_min_seen: int = WALL_MIN_SEEN) -> pl.DataFrame:
    """One prior per (map, k, row, col) from the counts (rules in the module docstring), for
    every K the counts have."""
    cell = ["map", "row", "col"]
    pooled = counts.group_by(cell).agg(
        pl.col("seen").sum().alias("all_seen"),
        pl.col("blocked").sum().alias("all_blocked"),
        pl.col("traces").sum().alias("all_traces"),
    )
    ks = counts.select(pl.col("k").unique().sort())
    grid = pooled.join(ks, how="cross").join(counts, on=[*cell, "k"], how="left")
    never_free = pl.col("all_blocked") == pl.col("all_seen")
    wall = (
        (pl.col("all_seen") >= wall_min_seen)
        & (pl.col("all_traces") >= WALL_MIN_TRACES)
        & never_free
    )
    rate_here = pl.col("blocked") / pl.col("seen")
    rate_all = pl.col("all_blocked") / pl.col("all_seen")
    prior = (
        pl.when(wall).then(PRIOR_WALL)
        .when(never_free).then(PRIOR_NONE)
        .when(pl.col("seen") > 0).then(rate_here)
        .otherwise(rate_all)
    )  # fmt: skip
    return (
        grid.select("map", "k", "row", "col", prior.cast(pl.Float32).alias("prior"))
        .with_columns(pl.col(["k", "row", "col"]).cast(pl.Int32))
        .sort("map", "k", "row", "col")
    )


def write_priors(table: pl.DataFrame, path: Path | None = None) -> Path:
    """Write the priors table as zstd Parquet, atomically (default: ``priors_file()``)."""
    path = priors_file() if path is None else path
    with replacing(path) as tmp:
        pq.write_table(table.to_arrow().cast(PRIORS_SCHEMA), tmp, compression="zstd")
    return path


def learn_priors(
    traces: Sequence[Path],
    maps: Sequence[GridMap],
    data_root: Path,
    out: Path | None = None,
    jobs: int = 1,
) -> dict[str, Any]:
    """Ingest the learning ``traces`` (under ``data_root``'s raw folder) through the log
    pipeline, count per cell and write the priors of ``maps`` to ``out``.

    Returns what was learned from: trace count and prior cells per kind.
    """
    dp = DataPaths(data_root)
    process_traces(dp, traces, Settings(), jobs=jobs, progress=False)
    table = priors_table(blockage_counts(dp, maps))
    out = write_priors(table, out)
    prior = table["prior"]
    return {
        "traces": len(traces),
        "data_root": str(data_root),
        "priors_file": str(out),
        "cells_wall": int((prior == PRIOR_WALL).sum()),
        "cells_rate": int((prior >= 0).sum()),
        "cells_none": int((prior == PRIOR_NONE).sum()),
    }
