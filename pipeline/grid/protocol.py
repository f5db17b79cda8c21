"""The benchmark protocol: maps x seeds x K x planners, one Parquet row per episode.

Results go to a folder: one compacted file per map (``<out>/map-<name>.parquet``, rows sorted by
planner, K and seed) and, while a run is under way, part files of finished chunks of episodes
(``<out>/part-*.parquet``), each written atomically by the parent process. A run folds its parts
into the map files every ``COMPACT_EVERY`` parts and when it ends (a map file is replaced
atomically before its parts are removed, and readers drop duplicate episodes, so a crash at any
point loses at most the chunks under way); a rerun skips every episode already in the folder
and first folds in what an interrupted run left. Every row carries the environment's version
(``ENV_VERSION``); a folder holds one version only, so results of different environments are
never mixed. Episode outcomes (success, steps, expansions) depend only on (map, seed, K,
planner), never on ``jobs``; the timing columns are measurements and vary between runs.
"""

from __future__ import annotations

import fcntl
import hashlib
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.core import paths
from pipeline.core.atomic import replacing
from pipeline.core.errors import SitcostError
from pipeline.core.workers import parallel_map
from pipeline.grid.astar import astar, search_buffers, unit_costs
from pipeline.grid.env import ENV_VERSION, HORIZON, RADIUS, GridEnv, Instance, Observation
from pipeline.grid.maps import GridMap
from pipeline.grid.planners import GridPlanner
from pipeline.grid.priors import priors_file, use_priors_file
from pipeline.grid.registry import make_planner

SUMMARY_SQL = paths.SQL / "grid_summary.sql"
CHUNK_SEEDS = 25  # episodes per part file: small enough to lose little on interrupt
COMPACT_EVERY = 400  # part files written before they are folded into the map files
KEY = ("map", "seed", "k", "planner")

EPISODE_SCHEMA = pa.schema(
    [
        ("map", pa.string()),
        ("seed", pa.int64()),
        ("k", pa.int32()),
        ("planner", pa.string()),
        ("env_version", pa.int32()),  # pipeline.grid.env.ENV_VERSION of the episode
        ("success", pa.bool_()),
        ("steps", pa.int32()),  # actions taken; the horizon when failed
        ("shortest", pa.int32()),  # static shortest start-goal path length
        ("failed_moves", pa.int32()),
        ("expansions", pa.int64()),  # A* expansions summed over the episode's decisions
        ("planner_seconds", pa.float64()),  # wall time inside the planner
        ("env_seconds", pa.float64()),  # wall time inside env.step
        ("decisions_per_s", pa.float64()),  # steps / planner_seconds
        ("decisions_per_s_total", pa.float64()),  # steps / (planner + env seconds)
    ]
)

StepObserver = Callable[[GridEnv, Observation, int, GridPlanner], None]
"""Called after every decision with the env (before its step), the observation acted on, the
action and the planner; e.g. a trace writer."""


@dataclass(frozen=True)
class Chunk:
    """Episodes of one map, K and planner over some seeds: the unit of work and of a part file."""

    map: str
    k: int
    planner: str
    seeds: tuple[int, ...]

    def part_name(self) -> str:
        digest = hashlib.sha1(repr(self.seeds).encode()).hexdigest()[:12]
        return f"part-{self.map}-k{self.k}-{self.planner}-{digest}.parquet"


def shortest_length(grid: GridMap, start: tuple[int, int], goal: tuple[int, int]) -> int:
    """Length of a shortest 4-connected path on the static map (-1 if none)."""
    h, w = grid.shape
    b = search_buffers(h, w, h * w)
    cost = np.zeros((h, w), np.int32)
    unit_costs(grid.blocked.astype(np.uint8), cost)
    _, _, found, length, _ = astar(
        cost, start[0] * w + start[1], goal[0] * w + goal[1], h * w,
        b.g, b.parent, b.seen, b.closed, b.heap_key, b.heap_node, b.stamp,
        np.zeros(h * w, np.int32),
    )  # fmt: skip
    return int(length) if found else -1


def run_episode(
    instance: Instance,
    planner_name: str,
    horizon: int = HORIZON,
    radius: int = RADIUS,
    observer: StepObserver | None = None,
) -> dict[str, Any]:
    """Play one episode; its row of ``EPISODE_SCHEMA``."""
    env = GridEnv(instance, horizon, radius)
    planner = make_planner(planner_name)
    planner.situate(instance.map.name, instance.k)
    planner.reset(env.shape, env.goal)
    obs = env.reset()
    clock = time.perf_counter
    t_plan = t_env = 0.0
    expansions = 0
    while not env.done:
        t0 = clock()
        action = planner.act(obs)
        t1 = clock()
        expansions += planner.expansions
        if observer is not None:
            observer(env, obs, action, planner)
        t2 = clock()
        obs = env.step(action)
        t3 = clock()
        t_plan += t1 - t0
        t_env += t3 - t2
    if observer is not None:
        observer(env, obs, -1, planner)
    steps = env.t
    return {
        "map": instance.map.name,
        "seed": instance.seed,
        "k": instance.k,
        "planner": planner_name,
        "env_version": ENV_VERSION,
        "success": env.success,
        "steps": steps,
        "shortest": shortest_length(instance.map, env.start, env.goal),
        "failed_moves": env.failed_moves,
        "expansions": expansions,
        "planner_seconds": t_plan,
        "env_seconds": t_env,
        "decisions_per_s": steps / t_plan if t_plan > 0 else 0.0,
        "decisions_per_s_total": steps / (t_plan + t_env) if t_plan + t_env > 0 else 0.0,
    }


def plan_chunks(
    maps: Sequence[GridMap],
    seeds: Sequence[int],
    ks: Sequence[int],
    planners: Sequence[str],
    done: set[tuple[str, int, int, str]],
) -> list[Chunk]:
    """The chunks of episodes not in ``done``, ordered K-major so early parts cover every K."""
    chunks: list[Chunk] = []
    for k in ks:
        for m in maps:
            for p in planners:
                todo = [s for s in seeds if (m.name, s, k, p) not in done]
                for i in range(0, len(todo), CHUNK_SEEDS):
                    chunks.append(Chunk(m.name, k, p, tuple(todo[i : i + CHUNK_SEEDS])))
    return chunks


def episode_files(out: Path) -> list[Path]:
    """The episode files of a results folder: compacted map files and part files, sorted."""
    if not out.is_dir():
        return []
    return sorted([*out.glob("map-*.parquet"), *out.glob("part-*.parquet")])


def folder_versions(out: Path) -> set[int]:
    """The environment versions of the episodes in ``out`` (1 for rows without the column:
    files written before versions were recorded)."""
    found: set[int] = set()
    for f in episode_files(out):
        schema = pq.read_schema(f)
        if "env_version" not in schema.names:
            found.add(1)
            continue
        column = pq.read_table(f, columns=["env_version"]).column("env_version")
        found.update(int(v) for v in pc.unique(column).to_pylist())
    return found


def check_version(out: Path) -> None:
    """SitcostError unless every episode in ``out`` is of this environment version."""
    other = sorted(folder_versions(out) - {ENV_VERSION})
    if other:
        raise SitcostError(
            f"{out}: holds episodes of environment version {', '.join(map(str, other))}; this is "
            f"version {ENV_VERSION}: results of different environments are never mixed, use "
            "another --out"
        )


def finished_episodes(out: Path) -> set[tuple[str, int, int, str]]:
    """(map, seed, k, planner) of every episode already in the files of ``out``."""
    files = episode_files(out)
    if not files:
        return set()
    check_version(out)
    table = pq.read_table([str(p) for p in files], columns=list(KEY))
    cols = [table.column(c).to_pylist() for c in KEY]
    return set(zip(*cols, strict=True))


def write_part(out: Path, chunk: Chunk, rows: list[dict[str, Any]]) -> Path:
    """Write one chunk's rows as a zstd Parquet part, atomically."""
    final = out / chunk.part_name()
    table = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA)
    with replacing(final) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return final


def map_file(out: Path, name: str) -> Path:
    """The compacted episode file of map ``name`` in ``out``."""
    return out / f"map-{name}.parquet"


def compact(out: Path) -> int:
    """Fold the part files of ``out`` into one file per map; how many parts were folded.

    Each map's file is rewritten atomically with its old rows and the new ones, without
    duplicate episodes (the first copy is kept), sorted by planner, K and seed; only then are
    the parts removed. The order of the rows does not depend on the order the parts came in.
    """
    parts = sorted(out.glob("part-*.parquet")) if out.is_dir() else []
    if not parts:
        return 0
    check_version(out)
    new = pa.concat_tables([pq.read_table(p, schema=EPISODE_SCHEMA) for p in parts])
    for name in sorted(set(new.column("map").to_pylist())):
        mine = new.filter(pc.equal(new.column("map"), name))
        target = map_file(out, name)
        tables = [pq.read_table(target, schema=EPISODE_SCHEMA), mine] if target.exists() else [mine]
        merged = pa.concat_tables(tables)
        keys = list(zip(*(merged.column(c).to_pylist() for c in KEY), strict=True))
        first: dict[tuple[Any, ...], int] = {}
        for i, key in enumerate(keys):
            first.setdefault(key, i)
        order = sorted(first.values(), key=lambda i: (keys[i][3], keys[i][2], keys[i][1]))
        with replacing(target) as tmp:
            pq.write_table(merged.take(order), tmp, compression="zstd")
    for p in parts:
        p.unlink()
    return len(parts)


_WORKER_MAPS: dict[str, GridMap] = {}
_WORKER_SETTINGS: tuple[int, int] = (HORIZON, RADIUS)
PRIOR_PLANNERS = ("observant-learned", "observant-learned-risk")  # need a priors file


def warm_up(planners: Sequence[str]) -> None:
    """Load every compiled kernel (numba cache) with a tiny episode per planner, so that the
    first timed decision does not pay for it."""
    tiny = GridMap("warm-up", np.zeros((24, 24), dtype=np.bool_))
    for p in planners:
        run_episode(Instance(tiny, 0, 1), p, horizon=8)


def _init_worker(
    maps: dict[str, GridMap], horizon: int, radius: int, planners: Sequence[str],
    priors: Path | None,
) -> None:  # fmt: skip
    global _WORKER_SETTINGS
    use_priors_file(priors)
    warm_up(sorted({"observant" if p in PRIOR_PLANNERS else p for p in planners}))  # (kernels)
    _WORKER_MAPS.clear()
    _WORKER_MAPS.update(maps)
    _WORKER_SETTINGS = (horizon, radius)


def _run_chunk(chunk: Chunk) -> tuple[Chunk, list[dict[str, Any]]]:
    grid = _WORKER_MAPS[chunk.map]
    horizon, radius = _WORKER_SETTINGS
    rows = [
        run_episode(Instance(grid, s, chunk.k), chunk.planner, horizon, radius) for s in chunk.seeds
    ]
    return chunk, rows


class Progress:
    """A progress line on a stream: done/total episodes, rate, ETA (redrawn on a terminal)."""

    def __init__(self, total: int, done: int, stream: TextIO = sys.stderr) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream
        self.t0 = time.monotonic()
        self.last = 0.0
        self.tty = stream.isatty()

    def update(self, n: int, final: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if not final and now - self.last < (0.5 if self.tty else 30.0):
            return
        self.last = now
        rate = (self.done - self.start_done) / max(now - self.t0, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta = time.strftime("%H:%M:%S", time.gmtime(left)) if left != float("inf") else "?"
        line = f"grid eval: {self.done}/{self.total} episodes, {rate:.1f} episodes/s, ETA {eta}"
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        if final and self.tty:
            self.stream.write("\n")
        self.stream.flush()


def _results(
    chunks: list[Chunk], maps: dict[str, GridMap], horizon: int, radius: int, jobs: int,
    priors: Path | None,
) -> Iterator[tuple[Chunk, list[dict[str, Any]]]]:  # fmt: skip
    planners = sorted({c.planner for c in chunks})
    yield from parallel_map(
        _run_chunk,
        chunks,
        jobs,
        initializer=_init_worker,
        initargs=(maps, horizon, radius, planners, priors),
        ordered=False,
    )


@contextmanager
def writing(out: Path) -> Iterator[None]:
    """Hold ``out``'s lock (``<out>/.lock``, an flock released when the process ends, also on a
    crash): two runs folding parts into the same map files would lose rows."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SitcostError(f"{out}: another run is writing this folder") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def run_protocol(
    maps: Sequence[GridMap],
    seeds: Sequence[int],
    ks: Sequence[int],
    planners: Sequence[str],
    out: Path,
    jobs: int = 1,
    horizon: int = HORIZON,
    radius: int = RADIUS,
    progress: TextIO | None = sys.stderr,
    priors: Path | None = None,
) -> int:
    """Run every missing episode of the protocol into ``out`` (part files, folded into one file
    per map as it goes and at the end); how many ran. ``priors``: the priors file of the
    planners that read learned priors (default ``pipeline.grid.priors.priors_file()``)."""
    for p in planners:
        make_planner(p)  # fail on an unknown name before any work
    wanted = priors if priors is not None else priors_file()
    if any(p in PRIOR_PLANNERS for p in planners) and not wanted.exists():
        raise SitcostError(f"{wanted}: no learned priors; run `sitcost grid learn` first")
    with writing(out):
        return _run(maps, seeds, ks, planners, out, jobs, horizon, radius, progress, priors)


def _run(
    maps: Sequence[GridMap], seeds: Sequence[int], ks: Sequence[int], planners: Sequence[str],
    out: Path, jobs: int, horizon: int, radius: int, progress: TextIO | None,
    priors: Path | None,
) -> int:  # fmt: skip
    compact(out)  # what an interrupted run left
    done = finished_episodes(out)
    chunks = plan_chunks(maps, seeds, ks, planners, done)
    total = len(maps) * len(seeds) * len(ks) * len(planners)
    todo = sum(len(c.seeds) for c in chunks)
    bar = Progress(total, total - todo, progress) if progress is not None else None
    by_name = {m.name: m for m in maps}
    pending = 0
    for chunk, rows in _results(chunks, by_name, horizon, radius, jobs, priors):
        write_part(out, chunk, rows)
        pending += 1
        if pending >= COMPACT_EVERY:
            pending -= compact(out)
        if bar is not None:
            bar.update(len(rows))
    compact(out)
    if bar is not None:
        bar.update(0, final=True)
    return todo


def summary(out: Path, planners: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The summary table per (k, planner, versus) of ``sql/grid_summary.sql`` over ``out``
    (episodes of this environment version only; duplicate episodes counted once)."""
    files = episode_files(out)
    if not files:
        raise SitcostError(f"{out}: no episode files (map-*.parquet, part-*.parquet)")
    check_version(out)
    con = duckdb.connect()
    try:
        cur = con.execute(
            SUMMARY_SQL.read_text(encoding="utf-8"),
            {"episodes": [str(f) for f in files], "env_version": ENV_VERSION},
        )
        names = [d[0] for d in cur.description]
        rows = [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
    finally:
        con.close()
    if planners is not None:
        rows = [r for r in rows if r["planner"] in planners]
    return rows
