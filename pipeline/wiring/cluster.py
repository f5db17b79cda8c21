"""The pipeline on a Dask cluster (dask.distributed): per-trace stages and per-arc tree fits.

One task per trace; the worker reads the trace's inputs and writes its Parquet partitions and
manifests itself, and only the manifests travel back to the client. On a local data root the
task is ``pipeline.wiring.shells.trace_task`` and the data root (and the raw files) must be at
the same path on every worker: a shared file system. On an object-store root
(``s3://bucket/prefix``) it is ``pipeline.wiring.remote.remote_trace_task``: the scheduler
passes the store's URL, the raw object's name and the settings, and each worker reads and
writes the bucket itself (a scratch root of its own, removed after), so the workers share no
folder with the client or with each other; each needs the AWS_* endpoint and credentials in
its environment. Each task is the same pure function of its trace's files as on one machine,
so the outputs are the same bytes, provided the workers run the same versions of the packages
that write them (checked before anything is submitted, see ``check_workers``).

A worker that dies mid-task loses nothing: the scheduler reruns the task on another worker (up to
``distributed.scheduler.allowed-failures`` times, default 3). Every write is atomic and a stage's
manifest is written last, so the rerun redoes exactly the stages the dead worker did not finish.
A trace that still kills every worker it lands on is set aside for this run (a ``process``
manifest with status rejected, nothing written), like a bad file; the next run tries it again.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import polars as pl

from pipeline.core import paths
from pipeline.core.errors import ClusterError
from pipeline.core.lock import data_lock
from pipeline.core.manifest import Manifest
from pipeline.core.paths import DataPaths
from pipeline.core.store import Stat, Store
from pipeline.formats import compact, db
from pipeline.stages.ingest import trace_id
from pipeline.wiring import bucket, fingerprint, index, remote, run, shells
from pipeline.wiring.shells import STAGES, Settings

try:
    from distributed import Client, Future, KilledWorker, LocalCluster, as_completed
except ImportError as exc:  # dask is the optional extra of the cluster mode
    raise ClusterError("the cluster mode needs Dask: pip install 'sitcost[cluster]'") from exc

if TYPE_CHECKING:
    from pipeline.model.costs import TrainingSettings
    from pipeline.stages.train import TrainResult

LOCAL_WORKERS = 2
RETRIES = 2  # reruns of a task that raised (e.g. a flaky shared file system), not of bad input
CONNECT_TIMEOUT_S = 20
# Packages whose versions change the bytes written (Parquet writer, numerics) or the results.
OUTPUT_PACKAGES = (
    "sitcost",
    "pyarrow",
    "polars",
    "numpy",
    "numba",
    "scipy",
    "scikit-learn",
    "mcap",
    "zstandard",
    "orjson",
    "duckdb",
)
# The modules a trace task or a tree fit runs (not the CLI, reports or the grid testbed): these
# and every pipeline module they import (pipeline.wiring.fingerprint.closure).
TASK_ROOTS = ("wiring/shells", "wiring/remote", "stages/train", "formats/compact", "formats/db")


def local_workers(scheduler: str) -> int | None:
    """Worker count of a ``local`` / ``local:N`` spec, None for a scheduler address."""
    if scheduler == "local":
        return LOCAL_WORKERS
    if scheduler.startswith("local:"):
        n = scheduler.removeprefix("local:")
        if not n.isdigit() or int(n) < 1:
            raise ClusterError(f"scheduler {scheduler!r}: expected local:N with N >= 1 workers")
        return int(n)
    if "://" not in scheduler:
        raise ClusterError(
            f"scheduler {scheduler!r}: expected local, local:N or an address "
            "such as tcp://host:8786"
        )
    return None


@contextmanager
def dask_client(scheduler: str) -> Iterator[Client]:
    """A client of ``scheduler``: ``local[:N]`` starts (and closes) N worker processes here,
    one thread each; an address (tcp://host:port) connects to an existing cluster."""
    n = local_workers(scheduler)
    if n is not None:
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        with cluster, Client(cluster) as client:  # type: ignore[no-untyped-call]
            yield client
        return
    try:
        client = Client(  # type: ignore[no-untyped-call]
            scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"
        )
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"scheduler {scheduler}: cannot connect ({exc})") from exc
    with client:
        yield client


def _dashboard_link(client: Client) -> str | None:
    """The scheduler's dashboard URL, or None when it has none (bokeh not installed there).

    Asked with a function of the standard library: the scheduler needs no sitcost install."""
    try:
        client.run_on_scheduler(importlib.metadata.version, "bokeh")  # type: ignore[no-untyped-call]
    except importlib.metadata.PackageNotFoundError:
        return None
    try:
        link = client.dashboard_link
    except KeyError:
        return None
    return link or None


def _versions(packages: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for p in packages:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = "missing"
    return out


def _code_fingerprint() -> str:
    """A hash of the sources of the modules the tasks run, of the schemas they write to and of
    the SQL they run (the training queries run on a worker)."""
    data = [*paths.SCHEMAS.rglob("*.json"), *paths.SQL.glob("*.sql")]
    return fingerprint.fingerprint(TASK_ROOTS, data)


# This process's fingerprint, taken when it imported the pipeline (a worker: on its first task).
CODE = _code_fingerprint()


def _code() -> str:
    return CODE


def _missing(files: list[str]) -> list[str]:
    return [f for f in files if not os.path.exists(f)]


def _unreadable(url: str, name: str) -> str | None:
    """Why this process cannot read object ``name`` of the store at ``url`` (None: it can)."""
    try:
        if Store(url).stat(name) is None:
            return f"{Store(url).url_of(name)}: no such object"
    except Exception as exc:  # an endpoint, credential or network fault: say which, in a line
        return (
            f"{Store(url).url_of(name)}: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        )
    return None


def _same_code(client: Client) -> None:
    """ClusterError if a worker runs other code or package versions than this process."""
    for worker, code in client.run(_code).items():
        if code != CODE:
            raise ClusterError(
                f"worker {worker}: pipeline code {code} differs from this "
                f"process's {CODE}; install the same revision on every worker"
            )
    here = _versions(OUTPUT_PACKAGES)
    for worker, theirs in client.run(_versions, OUTPUT_PACKAGES).items():
        diff = [f"{p} {theirs[p]} (here {v})" for p, v in here.items() if theirs[p] != v]
        if diff:
            raise ClusterError(
                f"worker {worker}: {', '.join(diff)}; outputs would differ from "
                "this machine's, install the same versions on every worker"
            )


def check_workers(client: Client, root: DataPaths | Store, files: list[Path] | list[str]) -> int:
    """Number of workers; ClusterError if one runs other code or package versions than this
    process, or cannot reach the data: on a local root, the root and the raw files at this
    process's paths; on a store, the first of ``files`` (raw object names) through its own
    client of the store (nothing of this machine's file system is assumed)."""
    _same_code(client)
    if isinstance(root, Store):
        probes = client.run(_unreadable, root.url, str(files[0])) if files else {}
        for worker, fault in probes.items():
            if fault:
                raise ClusterError(
                    f"worker {worker}: cannot read {fault} (every worker needs the store's "
                    "AWS_ENDPOINT_URL and credentials in its environment)"
                )
        return len(client.scheduler_info(n_workers=-1)["workers"])
    root.root.mkdir(parents=True, exist_ok=True)
    probe = [str(root.root.resolve())] + [str(Path(f).resolve()) for f in files[:1]]
    for worker, missing in client.run(_missing, probe).items():
        if missing:
            raise ClusterError(
                f"worker {worker}: cannot see {missing[0]} (the data root and "
                "the raw files must be at the same path on every worker)"
            )
    return len(client.scheduler_info(n_workers=-1)["workers"])


def _key(trace: str, parts: list[str]) -> str:
    return f"sitcost-process-{trace}-{hashlib.sha256('|'.join(parts).encode()).hexdigest()[:16]}"


def task_key(dp: DataPaths, file: Path, settings: Settings, force: bool = False) -> str:
    """A trace's task key: its data root, file, file version, the stages' settings and whether
    they all run again (``force``).

    The same work submitted twice (a second client, a retry) gets the same key, so the
    scheduler runs it once; a changed file or setting gets a new key.
    """
    what = [str(dp.root.resolve()), str(file.resolve()), shells.file_key(file)]
    what += [settings.key(s) for s in STAGES] + (["force"] if force else [])
    return _key(trace_id(file), what)


def store_task_key(
    store: Store, raw_name: str, objects: dict[str, Stat], settings: Settings, force: bool = False
) -> str:
    """task_key on an object-store root: the store's URL, the raw input's name and its objects'
    sizes and ETags (remote.object_key), the settings (with the root's rosbag.yaml), ``force``."""
    what = [store.url, raw_name, remote.object_key(raw_name, objects), settings.bag_config]
    what += [settings.key(s) for s in STAGES] + (["force"] if force else [])
    return _key(remote.trace_of(raw_name, list(objects) != [raw_name]), what)


class StoreTask(NamedTuple):
    """One trace's task on an object-store root: what travels to the worker (``args`` of
    remote.remote_trace_task: the store's URL, the raw input's name relative to it, the
    settings, force, and the names, sizes and ETags of the objects the task reads), its task
    key, its trace id and the input's URL for messages."""

    args: bucket.Work
    key: str
    trace: str
    shown: str


def store_tasks(store: Store, work: list[bucket.Work]) -> list[StoreTask]:
    """The tasks of bucket.process_store's ``work``: names, settings and object stats only,
    never a byte of the data nor a path of this machine."""
    out = []
    for w in work:
        _, name, settings, force, listing = w
        inside = name + "/"
        objects = {n: st for n, st in listing.items() if n == name or n.startswith(inside)}
        key = store_task_key(store, name, objects, settings, force)
        trace = remote.trace_of(name, list(objects) != [name])
        out.append(StoreTask(w, key, trace, store.url_of(name)))
    return out


# a submitted task: its trace id and how a message names its input
Submitted = dict[Future[Any], tuple[str, str]]


def _results(futures: Submitted) -> Iterator[shells.Result]:
    """(trace, manifests, seconds, index row) per finished task, in completion order (as
    shells.trace_task).

    Each result is released once fetched, so that a worker dying later does not make the
    scheduler recompute (and report as up to date) a trace that is already done.
    """
    pending = dict(futures)
    for fut in as_completed(list(pending)):  # type: ignore[no-untyped-call]
        trace, shown = pending.pop(fut)
        try:
            result: shells.Result = fut.result()
        except KilledWorker as exc:
            reason = f"{shown}: set aside, every worker that ran it died ({exc})"
            result = (trace, [Manifest("process", trace, "rejected", reason)], 0.0, None)
        fut.release()
        yield result


def _announce(client: Client, n: int, traces: int, progress: bool) -> None:
    if progress:
        link = _dashboard_link(client)
        print(
            f"dask: {client.scheduler_info()['address']}, {n} workers, {traces} traces; "
            f"dashboard {link or 'none (bokeh is not installed on the scheduler)'}",
            file=sys.stderr,
            flush=True,
        )


def process_traces_on_cluster(
    dp: DataPaths, files: Iterable[Path], settings: Settings, scheduler: str, progress: bool = True
) -> list[Manifest]:
    """process_traces with one task per trace on a Dask cluster: the same files written and
    the manifests of what ran, in trace order (for a trace rerun after its worker died, of the
    attempt that finished); one progress line per finished trace on stderr."""
    todo = run.unique_traces(files)
    # Workers may run in another directory: they get absolute paths. Tables name a file inside
    # the data root relative to the root, so this changes no output for the usual layout.
    dp = DataPaths(dp.root.absolute())
    todo = [f.absolute() for f in todo]
    settings = shells.for_dataset(settings, dp)
    # the lock is held here, by the client: workers write only the traces it submits
    with data_lock(dp.root, "sitcost process --scheduler"), dask_client(scheduler) as client:
        gone = run.prune_vanished(dp)
        rows, stale, redo = run.check_index(dp, todo, settings, gone)
        _announce(client, check_workers(client, dp, todo), len(todo), progress)
        tasks = {
            client.submit(
                shells.trace_task,
                (dp, f, settings, f in redo),
                key=task_key(dp, f, settings, f in redo),
                pure=False,
                retries=RETRIES,
            ): (trace_id(f), str(f))
            for f in stale
        }
        done: dict[str, list[Manifest]] = {}
        results = shells.indexed(_kept(_results(tasks), done), rows)
        shells.report_progress(results, len(stale), time.perf_counter(), progress)
        index.write(dp, rows.values())
        out = [m for f in stale for m in done[trace_id(f)]]
        run.compact_tables(dp, progress=progress, mapper=_dask_mapper(client))
    return out


def process_store_on_cluster(
    store: Store, settings: Settings, scheduler: str, progress: bool = True
) -> list[Manifest]:
    """bucket.process_store with one task per stale trace on a Dask cluster: each is
    remote.remote_trace_task on a worker, which reads and writes the bucket itself; the client
    holds the root's lease, lists the root, writes the processed index and folds the changes
    into the compacted layer (its leaves built here and PUT whole). The same objects as one
    process; the manifests of what ran."""
    with dask_client(scheduler) as client:

        def on_cluster(work: list[bucket.Work]) -> Iterator[shells.Result]:
            if not work:
                return
            n = check_workers(client, store, [work[0][1]])
            _announce(client, n, len(work), progress)
            tasks: Submitted = {
                client.submit(
                    remote.remote_trace_task, *t.args, key=t.key, pure=False, retries=RETRIES
                ): (t.trace, t.shown)
                for t in store_tasks(store, work)
            }
            yield from _results(tasks)

        return bucket.process_store(store, settings, progress=progress, run_tasks=on_cluster)


def _dask_mapper(client: Client) -> compact.Mapper:
    """Segment writes of a compaction as tasks on the workers (each writes its file on the shared
    file system and returns its name); the client commits the version."""

    def mapper(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
        futures = client.map(fn, items, pure=False, retries=RETRIES)
        out: list[Any] = client.gather(futures)  # type: ignore[no-untyped-call]
        return out

    return mapper


def _kept(
    results: Iterator[shells.Result], into: dict[str, list[Manifest]]
) -> Iterator[shells.Result]:
    """The results, unchanged, each also stored in ``into`` by trace."""
    for r in results:
        into[r[0]] = r[1]
        yield r


def train_on_cluster(
    root: DataPaths | Store, scheduler: str, settings: TrainingSettings | None = None
) -> TrainResult:
    """shells.train_stage (same settings, same files) with its training queries run on a
    worker (DuckDB over the compacted layer: on the shared file system, or on the bucket
    through the worker's own client of the store) and joblib's Dask backend active, so that
    the per-arc fits it maps with ``joblib.Parallel`` run on the workers. The models are
    written by this process (on a store: each PUT whole, the lookup last).

    A fit loop that does not go through joblib runs in this process, with the same result.
    """
    import joblib

    if isinstance(root, DataPaths):
        root = DataPaths(root.root.absolute())
    with dask_client(scheduler) as client, joblib.parallel_backend("dask"):

        def on_worker(where: DataPaths | Store, name: str, **params: Any) -> pl.DataFrame:
            # a Store travels as its URL
            out: pl.DataFrame = client.submit(db.query, where, name, pure=False, **params).result()
            return out

        return shells.train_stage(root, settings, run_query=on_worker)
