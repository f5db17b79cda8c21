"""Wiring of the per-trace stages: ingest -> viterbi -> traversals, for many traces at once.

Each stage of each trace runs only when its manifest is missing or its key (a fingerprint of its
input and settings) has changed, so a second run does nothing and a new trace costs only its own
work. Traces are independent; they are processed in a pool of worker processes. A run first
checks each trace against the processed index (pipeline.wiring.index: a few stats per trace)
and sends only the traces whose files changed to the workers.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
import time
from collections.abc import Callable, Iterable, Iterator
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
from pipeline.core.paths import DataPaths, safe_trace_id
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
from pipeline.wiring import index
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
    # how a bag's traversals are recovered (stages/recover/stage.py): auto, arcs, route or cells
    bag_recovery: str = "auto"

    def key(self, stage: str) -> str:
        """The stage's code fingerprint, settings and the schemas of what it writes."""
        own = {
            "ingest": (f"{self.max_inflate}", ("steps", "beliefs", "truth", "traces")),
            "viterbi": (f"{self.threshold!r}/{self.bag_recovery}", ("viterbi",)),
            "traversals": (
                f"{self.blame.value}/{self.partial_tail}/{self.bag_recovery}",
                ("events", "health"),
            ),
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
        "viterbi": (
            ("stages/viterbi", "stages/recover/stage", "formats/catalog"),
            [],
            (viterbi_stage,),
        ),
        "traversals": (
            ("stages/traversals", "stages/viterbi", "stages/recover/stage", "formats/catalog"),
            [],
            (traversals_stage, settled_events),
        ),
    }[stage]
    return fingerprint(roots, data, glue)


def file_key(path: Path) -> str:
    st = path.stat()  # one stat: a run checks every raw file with it
    if stat.S_ISDIR(st.st_mode):  # a rosbag2 folder: every file in it
        return ",".join(
            f"{p.name}:{p.stat().st_size}:{p.stat().st_mtime_ns}"
            for p in sorted(path.iterdir())
            if p.is_file()
        )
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
    "traversals": ("events", "health"),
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
    from pipeline.stages.recover import recovery_method
    from pipeline.stages.viterbi import RUNS_SCHEMA, viterbi_paths  # numba: only where needed

    row = trace_row(dp, trace)
    if row["kind"] != "robot":
        m = Manifest(
            "viterbi", trace, "skipped", f"{row['kind']} traces carry no belief model", key=key
        )
        write_manifest(dp, m)
        return m
    if recovery_method(row, settings.bag_recovery) != "cells":  # a bag on its own arc model
        tables.write_partition("viterbi", dp.viterbi, trace, pl.DataFrame(schema=RUNS_SCHEMA))
        m = Manifest("viterbi", trace, "ok", "recovered on its arc model", {"runs": 0}, key=key)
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
    from pipeline.stages.recover import bag_events, cells_health, recovery_method
    from pipeline.stages.viterbi import runs_to_all_states

    row = trace_row(dp, trace)
    try:
        model = trace_model(dp, trace)
        steps = tables.read_partition("steps", dp.steps, trace)
        method = recovery_method(row, settings.bag_recovery)
        if method in ("arcs", "route"):
            raw = Path(str(row["file"]))
            events, health = bag_events(
                raw if raw.is_absolute() else dp.root / raw,
                dp.root,
                steps,
                model.world,
                trace_zone(dp, trace), method,
            )  # fmt: skip
        else:
            runs = tables.read_partition("viterbi", dp.viterbi, trace)
            paths = runs_to_all_states(runs, what=f"viterbi of {trace}")
            events = runs_events(
                model, CellRoutes(model), runs, paths, steps, settings.blame, trace_zone(dp, trace)
            )
            health = None
    except (TraceError, SchemaError) as exc:
        return _fail(dp, "traversals", trace, str(row["file"]), exc, key)
    if row["partial"]:
        events = settled_events(events, int(str(row["n_steps"])), settings.partial_tail)
    if health is None or row["partial"]:
        health = cells_health(model.world, events, steps, "arcs" if health is not None else "cells")
    tables.write_partition("events", dp.events, trace, events)
    tables.write_partition("health", dp.health, trace, health)
    warning = str(health["warning"][0])
    m = Manifest("traversals", trace, "ok", warning, rows={"events": events.height}, key=key)
    write_manifest(dp, m)
    return m


def settled_events(events: pl.DataFrame, n_steps: int, tail: int) -> pl.DataFrame:
    """The events of a salvaged trace of ``n_steps`` that its truncation is unlikely to have
    changed: those ending before its last ``tail`` steps (an event running into the cut is
    always dropped), renumbered 0.. in order. Not a guarantee: the lost part could still have
    moved an earlier path (measured on the small dataset: 2 of 155 kept events)."""
    kept = events.filter(pl.col("exit_step") < min(n_steps - 1, n_steps - tail))
    return kept.with_columns(pl.int_range(pl.len()).cast(events["event"].dtype).alias("event"))


def process_trace(
    dp: DataPaths, file: Path, settings: Settings, force: bool = False
) -> list[Manifest]:
    """Bring one trace's per-trace stages up to date (``force``: run them all); returns the
    manifests of what ran."""
    return _process_trace(dp, file, settings, force)[0]


def _process_trace(
    dp: DataPaths, file: Path, settings: Settings, force: bool = False
) -> tuple[list[Manifest], str]:
    """process_trace, and the world print its later stages were keyed with ("" if none)."""
    trace = trace_id(file)
    ran: list[Manifest] = []
    key = f"{file_key(file)}|{settings.key('ingest')}"
    m = read_manifest(dp, "ingest", trace)
    # a stage reruns when its key changed, its outputs are gone, or a stage before it reran
    rerun = force or not (_fresh(m, key) and m is not None and _outputs_present(dp, m))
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
            for folder in (dp.viterbi, dp.events, dp.health):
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
    return ran, world or ""


def settings_keys(settings: Settings) -> str:
    """The stages' settings keys, as the processed index records them."""
    return "|".join(settings.key(s) for s in STAGES)


def index_row(
    dp: DataPaths, file: Path, settings: Settings, ran: list[Manifest], world: str
) -> index.Row | None:
    """The processed-index row of a trace process_trace just brought up to date, or None when
    the trace is no fixed point (the next run must check it the slow way): a run that raised,
    a rejection with no key (a vanished input), a world missing or altered."""
    trace = trace_id(file)
    if any(m.stage not in STAGES for m in ran) or file.is_dir():
        return None  # (a rosbag2 folder's key lists its files: left to the slow path)
    raw_key = file_key(file)
    ms = [read_manifest(dp, s, trace) for s in STAGES]
    first = ms[0]
    if first is None or first.key != f"{raw_key}|{settings.key('ingest')}":
        return None  # the file changed while it was processed
    if any(m is not None and not m.key for m in ms):
        return None
    if first.usable and world in ("", "missing"):
        return None
    path = str(dp.worlds / f"{world}.yaml") if first.usable and world != "-" else ""
    return index.Row(
        trace,
        os.path.abspath(file),
        raw_key,
        settings_keys(settings),
        path,
        index.stats(index.files(dp, trace, path)),
    )


Result = tuple[str, list[Manifest], float, index.Row | None]


Work = tuple[DataPaths, Path, Settings, bool]


def _worker(args: Work) -> Result:
    """process_trace of one file (forced or not): (trace, manifests of what ran, seconds, index
    row or None)."""
    dp, file, settings, force = args
    t0 = time.perf_counter()
    row = None
    try:
        ran, world = _process_trace(dp, file, settings, force)
        # the file went away just now: no row, the next run looks again
        with contextlib.suppress(FileNotFoundError):
            row = index_row(dp, file, settings, ran, world)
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
    return trace_id(file), ran, time.perf_counter() - t0, row


def raw_files(raw: Path) -> list[str]:
    """The inputs of a raw folder, sorted: its .mcap files and its rosbag2 folders (a folder
    holding metadata.yaml), as path strings, by os.scandir: an entry's type without a stat per
    file, the names sorted as strings (siblings sort as their names do), no Path per file
    (100,000 cost seconds)."""
    if not raw.is_dir():
        return []
    names = []
    with os.scandir(raw) as it:
        for e in it:
            n = e.name
            mcap = n.endswith(".mcap") and len(n) > 5  # = Path(n).suffix == ".mcap"
            if (mcap and e.is_file()) or os.path.isfile(os.path.join(e.path, "metadata.yaml")):
                names.append(n)
    folder = os.path.join(raw, "")
    return [folder + n for n in sorted(names)]


def unique_traces(files: Iterable[Path | str]) -> list[Path]:
    """The files, sorted, each once; UsageError when two of them give one trace id (their
    outputs would overwrite each other's)."""
    return [Path(f) for f in _listing(files)[0]]


# one stat of each input, taken once a run holds the lock: it gives the trace id (a folder's is
# its name), tells prune_vanished the file is there and check_index its key
Listing = tuple[list[str], list[str], list[os.stat_result | None]]


def _listing(files: Iterable[Path | str]) -> Listing:
    """(the files' paths, sorted, each once; their trace ids; a stat of each, None for one that
    is not there); UsageError when two of them give one trace id. Plain strings: Path hashing,
    comparison and is_dir on 100,000 files cost seconds."""
    # path order (the parts compared in turn), as Path sorts
    order = sorted({os.fspath(f) for f in files}, key=lambda s: s.split(os.sep))
    out: list[str] = []
    ids: list[str] = []
    sts: list[os.stat_result | None] = []
    seen: dict[str, str] = {}
    for s in order:
        try:
            st: os.stat_result | None = os.stat(s)
        except OSError:
            st = None
        name = s.rstrip(os.sep).rpartition(os.sep)[2]
        dot = name.rfind(".")
        if st is None or not stat.S_ISDIR(st.st_mode):  # = trace_id(f): a file's stem
            name = name[:dot] if 0 < dot < len(name) - 1 else name
        t = safe_trace_id(name)
        other = seen.setdefault(t, s)
        if other != s:
            if Path(other).resolve() != Path(s).resolve():
                raise UsageError(
                    f"{other} and {s} both give trace id {t!r}: rename one "
                    "(their outputs would overwrite each other's)"
                )
            continue
        out.append(s)
        ids.append(t)
        sts.append(st)
    return out, ids, sts


def _sources(dp: DataPaths) -> dict[str, str | None]:
    """The input file of every trace with tables: from the compacted traces and rejects tables
    (one read per leaf, not one per trace) and, for the traces changed since the last compaction,
    from their partitions; without a compacted version, from every trace's partitions."""
    if compact.read_version(dp) is None:
        known = {p.stem for stage in STAGES for p in (dp.manifests / stage).glob("*.json")}
        return {t: _source(dp, t) for t in known}
    out: dict[str, str | None] = {}
    root = f"{dp.root}{os.sep}"
    for table in ("rejects", "traces"):  # a traces row names the file as a rejects row does
        for f in compact.table_files(dp, table):
            got = pq.read_table(f, columns=["trace", "file"])
            for t, name in zip(got["trace"].to_pylist(), got["file"].to_pylist(), strict=True):
                out[t] = name if os.path.isabs(name) else root + name  # = dp.root / name
    dirty = dp.compact / "dirty"
    for e in os.scandir(dirty) if dirty.is_dir() else ():
        t = e.name.removeprefix(".taken-")
        out[t] = _source(dp, t)
    return out


def _source(dp: DataPaths, trace: str) -> str | None:
    """The input file a trace's tables came from (as its traces or rejects row names it)."""
    for table in ("traces", "rejects"):
        part = tables.partition_file(getattr(dp, table), trace)
        if part.exists():
            try:
                name = str(pq.read_table(part, columns=["file"]).column("file")[0])
            except (OSError, pa.ArrowException, IndexError):
                continue
            return name if os.path.isabs(name) else str(dp.root / name)
    return None


def prune_vanished(dp: DataPaths, present: Iterable[str] = ()) -> list[str]:
    """Remove every table partition and manifest of the traces whose input file is gone, so
    that SQL, training and reports follow raw/; returns their ids. ``present``: paths (as
    str(path)) this run has just found there, taken as there without another stat."""
    gone: list[str] = []
    if not dp.manifests.exists():
        return gone
    there = set(present)
    for trace, src in sorted(_sources(dp).items()):
        if src is None or src in there or os.path.exists(src):
            continue
        for table in PARTITIONED:
            tables.remove_partition(getattr(dp, table), trace)
        for stage in STAGES:
            dp.manifest(stage, trace).unlink(missing_ok=True)
        gone.append(trace)
    return gone


def process_traces(
    dp: DataPaths,
    files: Iterable[Path | str],
    settings: Settings,
    jobs: int = 1,
    progress: bool = True,
) -> list[Manifest]:
    """Process many traces, ``jobs`` at a time, then fold what changed into the compacted layer;
    prints one progress line per trace to stderr.

    Holds the data root's lock (a concurrent run waits); first drops the tables of traces whose
    input file is gone. UsageError when two files give one trace id."""
    out: list[Manifest] = []
    with data_lock(dp.root, "sitcost process"):
        listing = _listing(files)  # stat once the lock is held: a waiting run sees changes
        todo = listing[0]
        there = (f for f, st in zip(todo, listing[2], strict=True) if st is not None)
        gone = prune_vanished(dp, there)
        if progress and gone:
            print(
                f"removed the tables of {len(gone)} traces whose file is gone: "
                f"{', '.join(gone[:5])}{' ...' if len(gone) > 5 else ''}",
                file=sys.stderr,
                flush=True,
            )
        rows, stale, redo = check_index(dp, todo, settings, gone, listing)
        if progress and len(stale) < len(todo):
            print(
                f"{len(todo) - len(stale)} traces up to date (processed index), "
                f"{len(stale)} to check",
                file=sys.stderr,
                flush=True,
            )
        t0 = time.perf_counter()
        work = [(dp, f, settings, f in redo) for f in stale]
        results = _indexed(parallel_map(_worker, work, jobs), rows)
        out.extend(_report(results, len(stale), t0, progress))
        index.write(dp, rows.values())
        compact_tables(dp, jobs, progress)
    return out


def check_index(
    dp: DataPaths,
    todo: Iterable[Path | str],
    settings: Settings,
    gone: Iterable[str] = (),
    listing: Listing | None = None,
) -> tuple[dict[str, index.Row], list[Path], set[Path]]:
    """(the processed index less the rows of the stale and the gone traces, the files of the
    stale traces, those of them whose stages must all run again): stale are those with no
    row, or whose raw file, settings or checked files changed (index.verdict). ``listing``:
    _listing(todo), when the caller has it."""
    rows = index.read(dp)
    for t in gone:
        rows.pop(t, None)
    files, ids, sts = listing if listing is not None else _listing(todo)
    keys = settings_keys(settings)
    stale: list[Path] = []
    redo: set[Path] = set()
    check = index.Checker(dp)
    for f, t, st, raw in zip(files, ids, sts, _abspaths(files), strict=True):
        if st is None or stat.S_ISDIR(st.st_mode):  # gone since it was listed: process_trace
            rows.pop(t, None)  # says so; a rosbag2 folder: no row (index_row)
            stale.append(Path(f))
            continue
        raw_key = f"{st.st_size}:{st.st_mtime_ns}"  # = file_key(f)
        got = check.verdict(rows.get(t), raw, raw_key, keys)
        if got != index.FRESH:
            rows.pop(t, None)
            stale.append(Path(f))
        if got == index.REDO:
            redo.add(stale[-1])
    return rows, stale, redo


def _abspaths(paths: list[str]) -> Iterator[str]:
    """os.path.abspath of each path, its folder's made once (100,000 files of one folder)."""
    folders: dict[str, str] = {}
    for p in paths:
        head, _, name = p.rpartition(os.sep)
        if not head or name in ("", ".", ".."):
            yield os.path.abspath(p)
            continue
        d = folders.get(head)
        if d is None:
            d = folders[head] = os.path.join(os.path.abspath(head), "")
        yield d + name


def _indexed(results: Iterable[Result], rows: dict[str, index.Row]) -> Iterator[Result]:
    """The results, unchanged; the index rows they bring are added to ``rows``."""
    for r in results:
        if r[3] is not None:
            rows[r[0]] = r[3]
        yield r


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


def _report(results: Iterable[Result], total: int, t0: float, progress: bool) -> list[Manifest]:
    out: list[Manifest] = []
    for i, (trace, ran, _, _) in enumerate(results, 1):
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
            for m in ran:  # an implausible recovery (stages/recover/health.py)
                if m.stage == "traversals" and m.status == "ok" and m.reason:
                    print(
                        f"  warning: implausible recovery: {m.reason}", file=sys.stderr, flush=True
                    )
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
