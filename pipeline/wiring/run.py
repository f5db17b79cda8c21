"""Wiring of the per-trace stages: ingest -> viterbi -> traversals, for many traces at once.

Each stage of each trace runs only when its manifest is missing or its key (a fingerprint of its
input and settings) has changed, so a second run does nothing and a new trace costs only its own
work. Traces are independent; they are processed in a pool of worker processes.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.core import paths, tables
from pipeline.core.errors import SchemaError, SitcostError, TraceError, UsageError
from pipeline.core.lock import data_lock
from pipeline.core.manifest import Manifest, read_manifest, write_manifest
from pipeline.core.paths import DataPaths
from pipeline.core.workers import parallel_map
from pipeline.formats import compact
from pipeline.formats.catalog import stored_world, trace_model, trace_row, trace_zone
from pipeline.formats.db import PARTITIONED
from pipeline.formats.rosbag import DEFAULT_CONFIG
from pipeline.formats.trace import MAX_INFLATE
from pipeline.model.datasets import Recipe, RunSpec, runs
from pipeline.stages.ingest import display_path, ingest_trace, reject_row, trace_id
from pipeline.stages.traversals import (
    Blame,
    CellRoutes,
    runs_events,
)
from pipeline.wiring.fingerprint import fingerprint

if TYPE_CHECKING:
    from pipeline.stages.simulate import RoutePlanner


STAGES = ("ingest", "viterbi", "traversals")


@dataclass(frozen=True)
class Settings:
    """Settings of the per-trace stages; part of every manifest key."""

    threshold: float = 0.6  # Viterbi end steps: most likely state above this
    blame: Blame = Blame.CONNECTION
    max_inflate: int = MAX_INFLATE  # bytes one compressed chunk may inflate to
    # a salvaged trace's events ending in its last steps are dropped: the Viterbi paths that
    # would settle them are in the part that was lost (measured: 14 of 202 such events differ
    # from the whole trace's; with 30 steps dropped, 2 do)
    partial_tail: int = 30

    def key(self, stage: str) -> str:
        """The stage's code fingerprint, settings and the schemas of what it writes."""
        own = {
            "ingest": (f"{self.max_inflate}", ("steps", "beliefs", "truth", "traces")),
            "viterbi": (f"{self.threshold!r}", ("viterbi",)),
            "traversals": (f"{self.blame.value}/{self.partial_tail}", ("events",)),
        }[stage]
        return f"{stage}/{stage_code(stage)}/{own[0]}/{tables.schema_hash(*own[1])}"


@cache
def stage_code(stage: str) -> str:
    """Fingerprint of the code a stage runs (pipeline.wiring.fingerprint): the import closure of
    its modules, the files its code reads as its own, and its glue in this module (not
    process_trace, whose bookkeeping changes no stage's output)."""
    roots, data, glue = {
        "ingest": (
            ("stages/ingest",),
            [*sorted((paths.SCHEMAS / "mcap").glob("*.json")), DEFAULT_CONFIG],
            (),
        ),
        "viterbi": (("stages/viterbi", "formats/catalog"), [], (viterbi_stage,)),
        "traversals": (
            ("stages/traversals", "stages/viterbi", "formats/catalog"),
            [],
            (traversals_stage, settled_events),
        ),
    }[stage]
    return fingerprint(roots, data, glue)


def file_key(path: Path) -> str:
    if path.is_dir():  # a rosbag2 folder: every file in it
        return ",".join(
            f"{p.name}:{p.stat().st_size}:{p.stat().st_mtime_ns}"
            for p in sorted(path.iterdir())
            if p.is_file()
        )
    st = path.stat()
    return f"{st.st_size}:{st.st_mtime_ns}"


def _fresh(m: Manifest | None, key: str) -> bool:
    return m is not None and m.key == key


def _vanished(exc: BaseException) -> bool:
    """The failure is an input that is not there (any more): never a final verdict."""
    while exc is not None:
        if isinstance(exc, FileNotFoundError):
            return True
        exc = exc.__cause__  # type: ignore[assignment]
    return False


def _fail(dp: DataPaths, stage: str, trace: str, file: str, exc: Exception, key: str) -> Manifest:
    """Record a stage's rejection (rejects row + manifest). One caused by a vanished input gets
    no key, so the next run retries it instead of taking it as up to date."""
    reason = " ".join(str(exc).split())
    tables.write_partition(
        "rejects", dp.rejects, trace, reject_row(Path(file), stage, reason, False)
    )
    m = Manifest(stage, trace, "rejected", reason, key="" if _vanished(exc) else key)
    write_manifest(dp, m)
    return m


_OUTPUTS = {
    "ingest": ("steps", "beliefs", "traces"),
    "viterbi": ("viterbi",),
    "traversals": ("events",),
}


def _outputs_present(dp: DataPaths, m: Manifest) -> bool:
    """A usable manifest's partitions are all there (a removed partition means rerun)."""
    if m.status not in ("ok", "partial"):
        return True
    return all(tables.partition_file(getattr(dp, t), m.trace).exists() for t in _OUTPUTS[m.stage])


def world_print(dp: DataPaths, trace: str) -> str | None:
    """A fingerprint of the world a robot trace's later stages read: "missing" when nothing is
    stored under its hash, None when what is stored does not give that hash (altered), else the
    hash (content-addressed: the name says what is inside). "-" for other kinds of trace."""
    try:
        row = trace_row(dp, trace)
    except SchemaError:
        return "missing"
    if row["kind"] != "robot":
        return "-"
    h = str(row["world_hash"])
    try:
        stored_world(dp, h, str(row["file"]))
    except TraceError:
        return "missing" if not (dp.worlds / f"{h}.yaml").exists() else None
    return h


def viterbi_stage(dp: DataPaths, trace: str, settings: Settings, key: str) -> Manifest:
    """Most likely paths of one ingested trace -> its viterbi partition."""
    from pipeline.stages.viterbi import viterbi_paths  # numba: imported only where it is needed

    row = trace_row(dp, trace)
    if row["kind"] != "robot":
        m = Manifest(
            "viterbi", trace, "skipped", f"{row['kind']} traces carry no belief model", key=key
        )
        write_manifest(dp, m)
        return m
    try:
        model = trace_model(dp, trace)
        steps = tables.read_partition("steps", dp.steps, trace)
        beliefs = tables.read_partition("beliefs", dp.beliefs, trace)
        # a bag's trace names what stands as evidence for its steps (no sonar observations)
        evidence = orjson.loads(str(row["meta"])).get("evidence", "belief")
        runs = viterbi_paths(
            model,
            steps,
            beliefs,
            settings.threshold,
            evidence=evidence,
            origin=str(row["file"]),
        )
    except (TraceError, SchemaError) as exc:
        return _fail(dp, "viterbi", trace, str(row["file"]), exc, key)
    tables.write_partition("viterbi", dp.viterbi, trace, runs)
    m = Manifest(
        "viterbi",
        trace,
        "ok",
        rows={"runs": runs.height, "paths": int(runs["path"].n_unique())},
        key=key,
    )
    write_manifest(dp, m)
    return m


def traversals_stage(dp: DataPaths, trace: str, settings: Settings, key: str) -> Manifest:
    """Arc-traversal events of one trace from its Viterbi paths -> its events partition."""
    from pipeline.stages.viterbi import runs_to_all_states

    row = trace_row(dp, trace)
    try:
        model = trace_model(dp, trace)
        steps = tables.read_partition("steps", dp.steps, trace)
        runs = tables.read_partition("viterbi", dp.viterbi, trace)
        paths = runs_to_all_states(runs, what=f"viterbi of {trace}")
    except (TraceError, SchemaError) as exc:
        return _fail(dp, "traversals", trace, str(row["file"]), exc, key)
    events = runs_events(
        model, CellRoutes(model), runs, paths, steps, settings.blame, trace_zone(dp, trace)
    )
    if row["partial"]:
        events = settled_events(events, int(str(row["n_steps"])), settings.partial_tail)
    tables.write_partition("events", dp.events, trace, events)
    m = Manifest("traversals", trace, "ok", rows={"events": events.height}, key=key)
    write_manifest(dp, m)
    return m


def settled_events(events: pl.DataFrame, n_steps: int, tail: int) -> pl.DataFrame:
    """The events of a salvaged trace of ``n_steps`` that its truncation is unlikely to have
    changed: those ending before its last ``tail`` steps (an event running into the cut is
    always dropped), renumbered 0.. in order. Not a guarantee: the lost part could still have
    moved an earlier path (measured on the small dataset: 2 of 155 kept events)."""
    kept = events.filter(pl.col("exit_step") < min(n_steps - 1, n_steps - tail))
    return kept.with_columns(pl.int_range(pl.len()).cast(events["event"].dtype).alias("event"))


def process_trace(dp: DataPaths, file: Path, settings: Settings) -> list[Manifest]:
    """Bring one trace's per-trace stages up to date; returns the manifests of what ran."""
    trace = trace_id(file)
    ran: list[Manifest] = []
    key = f"{file_key(file)}|{settings.key('ingest')}"
    m = read_manifest(dp, "ingest", trace)
    # a stage reruns when its key changed, its outputs are gone, or a stage before it reran
    rerun = not (_fresh(m, key) and m is not None and _outputs_present(dp, m))
    world = world_print(dp, trace) if not rerun and m is not None and m.usable else ""
    if rerun or world in (None, "missing"):  # a removed or altered world: restore it
        m = ingest_trace(file, dp, settings.max_inflate)
        # a file removed while it was read is no verdict on it: no key, so it is read again
        final = m.status != "rejected" or file.exists()
        m = Manifest(m.stage, m.trace, m.status, m.reason, m.rows, key if final else "")
        write_manifest(dp, m)
        ran.append(m)
        world = world_print(dp, trace) if m.usable else ""
        rerun = True
    assert m is not None
    # the later stages read the stored world: a rejection for want of it is retried once it is
    # there (a trace without an attachment whose world another trace brings later)
    key = f"{key}|world={world}"
    stage_fns: list[tuple[str, Callable[[DataPaths, str, Settings, str], Manifest]]] = [
        ("viterbi", viterbi_stage),
        ("traversals", traversals_stage),
    ]
    for stage, fn in stage_fns:
        if not m.usable:
            for name, folder in (("viterbi", dp.viterbi), ("events", dp.events)):
                del name
                tables.remove_partition(folder, trace)
            break
        key = f"{key}|{settings.key(stage)}"
        m2 = read_manifest(dp, stage, trace)
        if rerun or not _fresh(m2, key) or m2 is None or not _outputs_present(dp, m2):
            m2 = fn(dp, trace, settings, key)
            ran.append(m2)
            rerun = True
        assert m2 is not None
        m = m2
    return ran


def _worker(args: tuple[DataPaths, Path, Settings]) -> tuple[str, list[Manifest], float]:
    dp, file, settings = args
    t0 = time.perf_counter()
    try:
        ran = process_trace(dp, file, settings)
    except FileNotFoundError:  # removed while the run went on: nothing to do, nothing final
        ran = [Manifest("process", trace_id(file), "skipped", f"{file}: removed during the run")]
    except OSError:  # disk full, permission denied: the machine's fault, not the file's; stop
        raise
    except Exception as exc:  # never lose the other traces to one bad file, nor to a bug
        reason = " ".join(f"{file}: {type(exc).__name__}: {exc}".split())
        if isinstance(exc, SitcostError):
            reason = " ".join(str(exc).split())
        tables.write_partition(
            "rejects",
            dp.rejects,
            trace_id(file),
            reject_row(display_path(file, dp), "process", reason, False),
        )
        ran = [Manifest("process", trace_id(file), "rejected", reason)]
    return trace_id(file), ran, time.perf_counter() - t0


def unique_traces(files: Iterable[Path]) -> list[Path]:
    """The files, sorted, each once; UsageError when two of them give one trace id (their
    outputs would overwrite each other's)."""
    todo = sorted(set(files))
    seen: dict[str, Path] = {}
    for f in todo:
        other = seen.setdefault(trace_id(f), f)
        if other != f and other.resolve() != f.resolve():
            raise UsageError(
                f"{other} and {f} both give trace id {trace_id(f)!r}: rename one "
                "(their outputs would overwrite each other's)"
            )
    return sorted({trace_id(f): f for f in todo}.values())


def _sources(dp: DataPaths) -> dict[str, Path | None]:
    """The input file of every trace with tables: from the compacted traces and rejects tables
    (one read per leaf, not one per trace) and, for the traces changed since the last compaction,
    from their partitions; without a compacted version, from every trace's partitions."""
    if compact.read_version(dp) is None:
        known = {p.stem for stage in STAGES for p in (dp.manifests / stage).glob("*.json")}
        return {t: _source(dp, t) for t in known}
    out: dict[str, Path | None] = {}
    for table in ("rejects", "traces"):  # a traces row names the file as a rejects row does
        for f in compact.table_files(dp, table):
            got = pq.read_table(f, columns=["trace", "file"])
            for t, name in zip(got["trace"].to_pylist(), got["file"].to_pylist(), strict=True):
                out[t] = Path(name) if Path(name).is_absolute() else dp.root / name
    dirty = dp.compact / "dirty"
    for e in os.scandir(dirty) if dirty.is_dir() else ():
        t = e.name.removeprefix(".taken-")
        out[t] = _source(dp, t)
    return out


def _source(dp: DataPaths, trace: str) -> Path | None:
    """The input file a trace's tables came from (as its traces or rejects row names it)."""
    for table in ("traces", "rejects"):
        part = tables.partition_file(getattr(dp, table), trace)
        if part.exists():
            try:
                name = str(pq.read_table(part, columns=["file"]).column("file")[0])
            except (OSError, pa.ArrowException, IndexError):
                continue
            p = Path(name)
            return p if p.is_absolute() else dp.root / p
    return None


def prune_vanished(dp: DataPaths) -> list[str]:
    """Remove every table partition and manifest of the traces whose input file is gone, so
    that SQL, training and reports follow raw/; returns their ids."""
    gone: list[str] = []
    if not dp.manifests.exists():
        return gone
    for trace, src in sorted(_sources(dp).items()):
        if src is None or src.exists():
            continue
        for table in PARTITIONED:
            tables.remove_partition(getattr(dp, table), trace)
        for stage in STAGES:
            dp.manifest(stage, trace).unlink(missing_ok=True)
        gone.append(trace)
    return gone


def process_traces(
    dp: DataPaths, files: Iterable[Path], settings: Settings, jobs: int = 1, progress: bool = True
) -> list[Manifest]:
    """Process many traces, ``jobs`` at a time, then fold what changed into the compacted layer;
    prints one progress line per trace to stderr.

    Holds the data root's lock (a concurrent run waits); first drops the tables of traces whose
    input file is gone. UsageError when two files give one trace id."""
    todo = unique_traces(files)
    out: list[Manifest] = []
    with data_lock(dp.root, "sitcost process"):
        gone = prune_vanished(dp)
        if progress and gone:
            print(
                f"removed the tables of {len(gone)} traces whose file is gone: "
                f"{', '.join(gone[:5])}{' ...' if len(gone) > 5 else ''}",
                file=sys.stderr,
                flush=True,
            )
        t0 = time.perf_counter()
        work = [(dp, f, settings) for f in todo]
        out.extend(_report(parallel_map(_worker, work, jobs), len(todo), t0, progress))
        compact_tables(dp, jobs, progress)
    return out


# ------------------------------------------------------------------------------ compaction
def local_mapper(jobs: int) -> compact.Mapper:
    def mapper(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
        return list(parallel_map(fn, items, jobs))

    return mapper


def compact_tables(
    dp: DataPaths, jobs: int = 1, progress: bool = True, mapper: compact.Mapper | None = None
) -> compact.Result:
    """pipeline.formats.compact.compact with the segment writes on ``jobs`` local processes
    (or ``mapper``); one line on stderr when it committed a version."""
    res = compact.compact(dp, mapper=mapper or local_mapper(jobs))
    if progress and res.version is not None:
        print(
            f"compacted {res.changed} changed traces: version {res.version}, "
            f"{res.leaves_written} leaves, {res.segments_written} segments written",
            file=sys.stderr,
            flush=True,
        )
    return res


def _report(
    results: Iterable[tuple[str, list[Manifest], float]], total: int, t0: float, progress: bool
) -> list[Manifest]:
    out: list[Manifest] = []
    for i, (trace, ran, _) in enumerate(results, 1):
        out.extend(ran)
        if progress:
            bad = [m for m in ran if m.status in ("rejected", "partial")]
            what = " ".join(f"{m.stage}:{m.status}" for m in ran) or "up to date"
            rate = i / max(time.perf_counter() - t0, 1e-9)
            eta = (total - i) / rate
            print(
                f"[{i}/{total}] {trace}: {what} ({rate:.1f} traces/s, ETA {eta:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
            for m in bad:
                print(f"  {m.stage} {m.status}: {m.reason}", file=sys.stderr, flush=True)
    return out


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def _simulate_one(args: tuple[RunSpec, Path, RoutePlanner | None]) -> tuple[str, float]:
    from pipeline.stages.simulate import simulate_trace

    run, out_dir, plan_route = args
    t0 = time.perf_counter()
    if run.output != "native":  # a Nav2 robot's bag
        from pipeline.stages.simulate_bag import simulate_bag

        simulate_bag(run, out_dir, run.output)
        return run.trace, time.perf_counter() - t0
    simulate_trace(run, out_dir, plan_route)
    return run.trace, time.perf_counter() - t0


def simulate_runs(
    todo: list[RunSpec], raw_dir: Path, jobs: int = 1, plan_route: RoutePlanner | None = None
) -> list[Path]:
    """Simulate runs into raw_dir (each leg planned by plan_route; default shortest path)."""
    raw_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    work = [(r, raw_dir, plan_route) for r in todo]
    for i, (trace, _) in enumerate(parallel_map(_simulate_one, work, jobs), 1):
        rate = i / max(time.perf_counter() - t0, 1e-9)
        print(
            f"[{i}/{len(work)}] simulated {trace} ({rate:.1f} traces/s, "
            f"ETA {(len(work) - i) / rate:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    return [raw_dir / r.raw_name() for r in todo]


def simulate_dataset(
    recipe: Recipe,
    raw_dir: Path,
    traces: list[str] | None = None,
    jobs: int = 1,
    force: bool = False,
) -> list[Path]:
    """Simulate a recipe's runs (or the named ones) into raw_dir, skipping traces that exist."""
    todo = [r for r in runs(recipe) if traces is None or r.trace in traces]
    if not force:
        todo = [r for r in todo if not (raw_dir / r.raw_name()).exists()]
    return simulate_runs(todo, raw_dir, jobs)
