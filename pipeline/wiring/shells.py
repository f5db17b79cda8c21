"""The stage shells: read a stage's inputs, call the pure stage, write its outputs and manifest.

Both executors run these: the local pool (pipeline.wiring.run) and the Dask cluster
(pipeline.wiring.cluster). A per-trace task (``trace_task``) brings one trace's stages up to
date: each stage runs only when its manifest is missing or its key (a fingerprint of its code,
input and settings) has changed, so a second run does nothing and a new trace costs only its
own work. ``train_stage`` fits the lookup from the compacted layer and writes it with its tree
files; ``simulate_task`` writes one simulated run.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import orjson
import polars as pl

from pipeline.core import paths, tables
from pipeline.core.atomic import write_json
from pipeline.core.errors import SchemaError, SitcostError, TraceError
from pipeline.core.manifest import Manifest, read_manifest, write_manifest
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world, stored_world, trace_model, trace_row, trace_zone
from pipeline.formats.rosbag import DEFAULT_CONFIG, config_key
from pipeline.formats.trace import MAX_INFLATE
from pipeline.model import costs
from pipeline.model.costs import TrainingSettings
from pipeline.model.datasets import RunSpec
from pipeline.model.world import World
from pipeline.stages.ingest import display_path, ingest_trace, reject_row, trace_id
from pipeline.stages.ingest.common import MAX_REASON, one_line
from pipeline.stages.traversals import (
    Blame,
    CellRoutes,
    runs_events,
)
from pipeline.wiring import index
from pipeline.wiring.fingerprint import fingerprint

if TYPE_CHECKING:
    from pipeline.stages.simulate import RoutePlanner
    from pipeline.stages.train import TrainOutput, TrainResult


STAGES = ("ingest", "viterbi", "traversals")


@dataclass(frozen=True)
class Settings:
    """Settings of the per-trace stages; part of every manifest key."""

    threshold: float = 0.6  # Viterbi end steps: most likely state above this
    blame: Blame = Blame.CONNECTION
    max_inflate: int = MAX_INFLATE  # bytes one compressed chunk may inflate to
    # a salvaged trace's events ending in its last steps are dropped: the Viterbi paths that
    # would settle them are in the part that was lost
    partial_tail: int = 30
    bag_config: str = ""  # the data root's own rosbag.yaml (rosbag.config_key); "" for none
    # how a bag's traversals are recovered (stages/recover/stage.py): auto, arcs, route or cells
    bag_recovery: str = "auto"

    def key(self, stage: str) -> str:
        """The stage's code fingerprint, settings and the schemas of what it writes."""
        bags = f"/bags={self.bag_config}" if self.bag_config else ""
        own = {
            "ingest": (f"{self.max_inflate}{bags}", ("steps", "beliefs", "truth", "traces")),
            "viterbi": (f"{self.threshold!r}/{self.bag_recovery}", ("viterbi",)),
            "traversals": (
                f"{self.blame.value}/{self.partial_tail}/{self.bag_recovery}",
                ("events", "health"),
            ),
        }[stage]
        return f"{stage}/{stage_code(stage)}/{own[0]}/{tables.schema_hash(*own[1])}"


def for_dataset(settings: Settings, dp: DataPaths) -> Settings:
    """The settings with the data root's own bag config in the ingest key (a changed
    rosbag.yaml, such as the world a reject asked for, makes every trace ingest again)."""
    return replace(settings, bag_config=config_key(dp.root))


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
            ("stages/viterbi", "stages/recover/method", "formats/catalog"),
            [],
            (viterbi_stage,),
        ),
        "traversals": (
            (
                "stages/traversals",
                "stages/viterbi",
                "stages/recover/method",
                "stages/recover/stage",
                "formats/catalog",
            ),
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


def _md5(path: Path) -> str:
    with path.open("rb") as f:
        return hashlib.file_digest(f, "md5").hexdigest()


def raw_digest(path: Path) -> str:
    """The content digest an ingest manifest records (Manifest.digest): a file's MD5 (hex); a
    rosbag2 folder's, each file directly in it as ``<name>:<md5>``, joined by commas (as
    file_key lists them). A single-part object's ETag is the same MD5 (pipeline.wiring.remote)."""
    if path.is_dir():
        return ",".join(f"{p.name}:{_md5(p)}" for p in sorted(path.iterdir()) if p.is_file())
    return _md5(path)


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


OUTPUTS = {  # what each stage writes: a usable manifest without them means rerun
    "ingest": ("steps", "beliefs", "traces"),
    "viterbi": ("viterbi",),
    "traversals": ("events", "health"),
}


def _outputs_present(dp: DataPaths, m: Manifest) -> bool:
    """A usable manifest's partitions are all there (a removed partition means rerun)."""
    if m.status not in ("ok", "partial"):
        return True
    return all(tables.partition_file(getattr(dp, t), m.trace).exists() for t in OUTPUTS[m.stage])


def _world_print(dp: DataPaths, trace: str) -> str | None:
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
    from pipeline.stages.recover.method import recovery_method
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
    from pipeline.stages.recover.method import recovery_method
    from pipeline.stages.recover.stage import bag_events, cells_health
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
    moved an earlier path."""
    kept = events.filter(pl.col("exit_step") < min(n_steps - 1, n_steps - tail))
    return kept.with_columns(pl.int_range(pl.len()).cast(events["event"].dtype).alias("event"))


def process_trace(
    dp: DataPaths, file: Path, settings: Settings, force: bool = False, raw_key: str = ""
) -> list[Manifest]:
    """Bring one trace's per-trace stages up to date (``force``: run them all); returns the
    manifests of what ran. ``raw_key``: the input's key when not file_key(file) (an object's
    ETag-based key, pipeline.wiring.remote)."""
    return _process_trace(dp, file, settings, force, raw_key)[0]


def _process_trace(
    dp: DataPaths, file: Path, settings: Settings, force: bool = False, raw_key: str = ""
) -> tuple[list[Manifest], str]:
    """process_trace, and the world print its later stages were keyed with ("" if none)."""
    trace = trace_id(file)
    ran: list[Manifest] = []
    raw = raw_key or file_key(file)
    key = f"{raw}|{settings.key('ingest')}"
    m = read_manifest(dp, "ingest", trace)
    # a stage reruns when its key changed, its outputs are gone, or a stage before it reran
    rerun = force or not (_fresh(m, key) and m is not None and _outputs_present(dp, m))
    world = _world_print(dp, trace) if not rerun and m is not None and m.usable else ""
    if rerun or world in (None, "missing"):  # a removed or altered world: restore it
        m = ingest_trace(file, dp, settings.max_inflate)
        # a file removed while it was read is no verdict on it: no key, so it is read again
        final = m.status != "rejected" or file.exists()
        digest = raw_digest(file) if final else ""
        if digest and not raw_key and file_key(file) != raw:  # changed since it was keyed
            digest = ""
        m = Manifest(m.stage, m.trace, m.status, m.reason, m.rows, key if final else "", digest)
        write_manifest(dp, m)
        ran.append(m)
        world = _world_print(dp, trace) if m.usable else ""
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
    dp: DataPaths,
    file: Path,
    settings: Settings,
    ran: list[Manifest],
    world: str,
    raw_key: str = "",
) -> index.Row | None:
    """The processed-index row of a trace process_trace just brought up to date, or None when
    the trace is no fixed point (the next run must check it the slow way): a run that raised,
    a rejection with no key (a vanished input), a world missing or altered."""
    trace = trace_id(file)
    if any(m.stage not in STAGES for m in ran):
        return None  # (a rosbag2 folder's key lists its files: left to the slow path)
    raw_key = raw_key or file_key(file)
    ms = [read_manifest(dp, s, trace) for s in STAGES]
    first = ms[0]
    if first is None or first.key != f"{raw_key}|{settings.key('ingest')}":
        return None  # the file changed while it was processed
    if any(m is not None and not m.key for m in ms):
        return None
    if first.usable and world in ("", "missing"):
        return None
    path = index.world_file(world) if first.usable and world != "-" else ""
    return index.Row(
        trace,
        index.Root(dp).relative(os.path.abspath(file)),
        raw_key,
        settings_keys(settings),
        path,
        index.stats(index.files(dp, trace, path)),
    )


Result = tuple[str, list[Manifest], float, index.Row | None]


Work = tuple[DataPaths, Path, Settings, bool]


def trace_task(args: Work) -> Result:
    """process_trace of one file (forced or not): (trace, manifests of what ran, seconds, index
    row or None)."""
    return run_trace(*args)


def run_trace(
    dp: DataPaths, file: Path, settings: Settings, force: bool = False, raw_key: str = ""
) -> Result:
    """trace_task of one file (``raw_key``: as process_trace takes it): a bad file, or a bug,
    gives a rejection of that trace, never an exception (but OSError: the machine's fault)."""
    t0 = time.perf_counter()
    row = None
    try:
        ran, world = _process_trace(dp, file, settings, force, raw_key)
        # the file went away just now: no row, the next run looks again
        with contextlib.suppress(FileNotFoundError):
            row = index_row(dp, file, settings, ran, world, raw_key)
    except FileNotFoundError:  # removed while the run went on: nothing to do, nothing final
        ran = [Manifest("process", trace_id(file), "skipped", f"{file}: removed during the run")]
    except OSError:  # disk full, permission denied: the machine's fault, not the file's; stop
        raise
    except Exception as exc:  # never lose the other traces to one bad file, nor to a bug
        reason = " ".join(f"{file}: {type(exc).__name__}: {exc}".split())[:MAX_REASON]
        if isinstance(exc, SitcostError):
            reason = one_line(exc)
        tables.write_partition(
            "rejects",
            dp.rejects,
            trace_id(file),
            reject_row(display_path(file, dp), "process", reason, False),
        )
        ran = [Manifest("process", trace_id(file), "rejected", reason)]
    return trace_id(file), ran, time.perf_counter() - t0, row


def indexed(results: Iterable[Result], rows: dict[str, index.Row]) -> Iterator[Result]:
    """The results, unchanged; the index rows they bring are added to ``rows``."""
    for r in results:
        if r[3] is not None:
            rows[r[0]] = r[3]
        yield r


def report_progress(
    results: Iterable[Result], total: int, t0: float, progress: bool
) -> list[Manifest]:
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


def simulate_task(args: tuple[RunSpec, Path, RoutePlanner | None]) -> tuple[str, float]:
    from pipeline.stages.simulate import simulate_trace

    run, out_dir, plan_route = args
    t0 = time.perf_counter()
    if run.output != "native":  # a Nav2 robot's bag
        from pipeline.stages.simulate_bag import simulate_bag

        simulate_bag(run, out_dir, run.output)
        return run.trace, time.perf_counter() - t0
    simulate_trace(run, out_dir, plan_route)
    return run.trace, time.perf_counter() - t0


def train_stage(
    dp: DataPaths | Store,
    settings: TrainingSettings | None = None,
    world: World | None = None,
    run_query: Callable[..., pl.DataFrame] = db.query,
) -> TrainResult:
    """Fit the lookup of a data root (pipeline.stages.train.train_all; default settings: those of
    ``sitcost train``) and write it with its settings and the tree files, removing the tree files
    of arcs that lost theirs. With the pooled prior and no ``world``, the dataset's world (none
    without ingested traces: the prior is then flat, and recorded so).

    The training queries read the compacted layer through ``run_query(dp, name, **params)``
    (pipeline.formats.db.query here; a cluster runs them on a worker). On an object-store root
    the models are written in a scratch folder and each PUT whole, the lookup last (it is what
    says a training finished); ``files`` are then the objects' names under the root.
    """
    from pipeline.stages.train import TrainResult, train_all  # scikit-learn: only where needed

    s = settings or TrainingSettings()
    events = run_query(dp, "training_set", min_events=1, half_life_days=s.half_life_days)
    counts = run_query(dp, "arc_events", min_events=s.min_events)
    ingested = db.read_version(dp) is not None if isinstance(dp, Store) else dp.traces.is_dir()
    if s.prior == "pooled" and world is None and ingested and events.height:
        world = dataset_world(dp)
    out = train_all(events, counts, world, s)
    if isinstance(dp, Store):
        return TrainResult(**vars(out.summary), files=_put_models(dp, out))
    files = _write_models(dp, out)
    keep = {p.name for p in files}
    for stale in dp.trees.glob("arc-*.json"):  # trees of arcs that lost theirs
        if stale.name not in keep:
            stale.unlink()
    return TrainResult(**vars(out.summary), files=tuple(files))


def _write_models(dp: DataPaths, out: TrainOutput) -> list[Path]:
    """Write a training's lookup (Parquet and JSON) and tree files under ``dp``; the files."""
    costs.write_lookup(out.table, dp.costs, dp.models / "costs.json", out.settings)
    files = [dp.costs, dp.models / "costs.json"]
    for arc, doc in out.trees.items():
        files.append(dp.trees / f"arc-{arc}.json")
        write_json(files[-1], doc)
    return files


def _put_models(store: Store, out: TrainOutput) -> tuple[Path, ...]:
    """The models of :func:`_write_models` written in a scratch folder, each PUT whole; the
    tree objects of arcs that lost theirs deleted; the lookup PUT last. The names written."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="sitcost-train-") as tmp:
        scratch = DataPaths(Path(tmp))
        names = [f.relative_to(scratch.root).as_posix() for f in _write_models(scratch, out)]
        lookup, rest = names[0], names[1:]
        for name in rest:
            store.put(scratch.root / name, name)
        for stale in store.list("models/trees"):
            if stale not in rest:
                store.delete(stale)
        store.put(scratch.root / lookup, lookup)
    return tuple(Path(n) for n in names)
