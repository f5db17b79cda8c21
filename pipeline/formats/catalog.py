"""What a dataset holds: its traces and the compiled model each one was logged under.

:func:`dataset_world`, :func:`stored_world` and :func:`scan` read a local root (DataPaths) or an
object-store root (a Store: the compacted segments through pyarrow on its filesystem, the world
specs as objects)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import orjson
import polars as pl

from pipeline.core import tables
from pipeline.core.errors import TraceError, WorldSpecError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats import compact, db
from pipeline.model.clock import DEFAULT_ZONE
from pipeline.model.pomdp import Model, compile_world
from pipeline.model.world import Noise, World, parse_world


def trace_row(dp: DataPaths, trace: str) -> dict[str, object]:
    """The traces-table row of one ingested trace."""
    return tables.read_partition("traces", dp.traces, trace).row(0, named=True)


def trace_zone(dp: DataPaths, trace: str) -> str:
    """The IANA time zone an ingested trace was logged in (``UTC`` for traces before zones)."""
    meta = orjson.loads(str(trace_row(dp, trace)["meta"]))
    return str(meta.get("timezone", DEFAULT_ZONE))


def noise_from_json(text: str, origin: str = "noise") -> Noise:
    """The noise model of a trace from its JSON text; TraceError naming ``origin`` if malformed."""
    try:
        d = orjson.loads(text)
        advance = tuple(float(p) for p in d["advance"])
        if len(advance) != 3:
            raise ValueError(f"advance has {len(advance)} probabilities, not 3")
        return Noise(float(d["sensor_false"]), advance, float(d["turn_fail"]))
    except (orjson.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        what = f"missing key {exc}" if isinstance(exc, KeyError) else " ".join(str(exc).split())
        raise TraceError(origin, f"noise model is malformed ({what})") from exc


_WORLDS: dict[str, World] = {}
_HEX = frozenset("0123456789abcdef")


def stored_world(dp: db.Root, world_hash: str, origin: str) -> World:
    """The world spec stored under its hash by ingest; parsed once per process per text.

    Raises TraceError when the hash is not a hex hash (it would name a path), when nothing is
    stored under it, or when what is stored does not give that hash."""
    if not world_hash or not set(world_hash) <= _HEX or len(world_hash) > 64:
        raise TraceError(origin, f"world hash {world_hash[:40]!r} is not a hex hash")
    name = f"worlds/{world_hash}.yaml"
    path = dp.url_of(name) if isinstance(dp, Store) else str(dp.root / name)
    try:
        text = dp.read_bytes(name).decode() if isinstance(dp, Store) else Path(path).read_text()
    except FileNotFoundError as exc:
        raise TraceError(origin, f"world spec {world_hash} not attached or stored") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise TraceError(origin, f"stored world spec {world_hash} unreadable ({exc})") from exc
    key = hashlib.sha256(text.encode()).hexdigest()
    if key not in _WORLDS:
        try:
            _WORLDS[key] = parse_world(text, str(path))
        except WorldSpecError as exc:
            raise TraceError(origin, " ".join(str(exc).split())) from exc
    world = _WORLDS[key]
    if world.hash != world_hash:
        raise TraceError(
            origin, f"stored world spec {world_hash} has hash {world.hash}: it was altered"
        )
    return world


def trace_model(dp: DataPaths, trace: str) -> Model:
    """The POMDP a trace was logged under: its attached world spec compiled with its noise.

    Raises TraceError when the world spec is not there or does not give the recorded model hash.
    """
    return row_model(dp, trace_row(dp, trace))


def row_model(dp: DataPaths, row: dict[str, object]) -> Model:
    """trace_model of a traces-table row already read (from either layer)."""
    model = compile_world(
        stored_world(dp, str(row["world_hash"]), str(row["file"])),
        noise_from_json(str(row["noise"]), str(row["file"])),
    )
    if model.hash != row["model_hash"]:
        raise TraceError(
            row["file"], f"model hash {model.hash} differs from the recorded {row['model_hash']}"
        )
    return model


def dataset_world(dp: db.Root, name: str | None = None) -> World:
    """The world of a dataset's robot traces (the one named, if it holds several)."""
    root = dp if isinstance(dp, Store) else dp.root
    if db.read_version(dp) is None:
        raise TraceError(root, "no ingested traces: run `sitcost process` first")
    rows = (
        scan(dp, "traces")
        .filter(pl.col("kind") == "robot")
        .select("world", "world_hash")
        .unique()
        .sort("world", "world_hash")
        .collect()
    )
    if name is not None:
        rows = rows.filter(pl.col("world") == name)
    if rows.height != 1:
        raise TraceError(
            root,
            f"{rows.height} robot worlds in the dataset "
            f"({', '.join(rows['world'].to_list())}): name one with --world",
        )
    return stored_world(dp, str(rows["world_hash"][0]), str(root))


def ingested_traces(dp: DataPaths) -> list[str]:
    """Ids of every ingested trace (a row in the compacted traces table), sorted."""
    return sorted(scan(dp, "traces").select("trace").collect()["trace"].to_list())


def scan(dp: db.Root, table: str) -> pl.LazyFrame:
    """A table of the compacted layer as one lazy frame (an empty one of its schema if it has no
    rows yet)."""
    if isinstance(dp, Store):
        return _scan_store(dp, table)
    files = compact.table_files(dp, table)
    if not files:
        return _empty(table)
    return pl.scan_parquet(files)


def _empty(table: str) -> pl.LazyFrame:
    empty = pl.from_arrow(compact.segment_schema(table).empty_table())
    assert isinstance(empty, pl.DataFrame)
    return empty.lazy()


def _scan_store(store: Store, table: str) -> pl.LazyFrame:
    """scan of an object-store root: a pyarrow dataset of the segments on the Store's
    filesystem (filters and column choices pushed into the reads)."""
    import pyarrow.dataset as ds
    import pyarrow.fs as pafs

    v = db.read_version(store)
    files = [] if v is None else [store.key(f"compact/{f}") for f in v.files(table)]
    if not files:
        return _empty(table)
    fs = pafs.PyFileSystem(pafs.FSSpecHandler(db.reading_fs(store.url)))
    data = ds.dataset(files, format="parquet", filesystem=fs)
    return pl.scan_pyarrow_dataset(data)
