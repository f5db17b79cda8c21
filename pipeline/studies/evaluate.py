"""Recovery accuracy against the truth channel: the paper's method and the naive baseline.

True traversals come from the true state sequence through the same arc mapping; a recovered
traversal matches a true one on the same arc whose time interval overlaps it (one-to-one, the
largest overlap first). Naive recovery takes the most likely state of each step's belief; the majority variant keeps
the events that at least half of the Viterbi paths able to see them agree on.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipeline.core import tables
from pipeline.core.atomic import write_json
from pipeline.core.manifest import read_manifest
from pipeline.core.paths import DataPaths
from pipeline.core.workers import parallel_map
from pipeline.formats import compact
from pipeline.formats.catalog import ingested_traces, row_model, trace_model, trace_row
from pipeline.model.datasets import Recipe
from pipeline.model.pomdp import Model
from pipeline.stages.traversals import (
    Blame,
    CellRoutes,
    PathFound,
    events_table,
    merge_paths,
    path_traversals,
    runs_events,
)

# viterbi: every event (the paper keeps every path's hypothesis); viterbi_majority: events found
# by at least half the paths that could have (support_share >= MAJORITY); naive: per-step argmax.
METHODS = ("viterbi", "viterbi_majority", "naive")
MAJORITY = 0.5


def naive_states(beliefs: pl.DataFrame, n_steps: int) -> np.ndarray:
    """The most likely state of each step's logged belief, (n_steps,) int64."""
    top = beliefs.sort(["step", "prob", "state"], descending=[False, True, False]).unique(
        "step", keep="first", maintain_order=True
    )
    out = np.zeros(n_steps, dtype=np.int64)
    out[top["step"].to_numpy()] = top["state"].to_numpy()
    return out


def _single_path_events(
    model: Any, routes: CellRoutes, states: np.ndarray, steps: pl.DataFrame, blame: Blame
) -> pl.DataFrame:
    trs = path_traversals(model, routes, states, steps, blame)
    return events_table(model, steps, merge_paths([PathFound(0, len(states) - 1, 1.0, trs)]))


def true_events(dp: DataPaths, trace: str, blame: Blame = Blame.CONNECTION) -> pl.DataFrame:
    """The traversals of a trace's true state sequence (events schema; needs the truth channel)."""
    model = trace_model(dp, trace)
    steps = tables.read_partition("steps", dp.steps, trace)
    states = tables.read_partition("truth", dp.truth, trace)["state"].to_numpy()
    return _single_path_events(model, CellRoutes(model), states, steps, blame)


def truth_rows(dp: DataPaths) -> Iterator[tuple[Model, dict[str, pl.DataFrame]]]:
    """(model, rows of its traces, steps and truth tables) of every trace with the truth
    channel, in trace order, read from the compacted layer a chunk of one leaf at a time."""
    for files, traces in compact.leaves(dp):
        for i in range(0, len(traces), CHUNK):
            rows = _chunk_rows(files, traces[i : i + CHUNK], ("traces", "steps", "truth"))
            for got in rows.values():
                if got["traces"].height and got["traces"]["has_truth"][0]:
                    yield row_model(dp, got["traces"].row(0, named=True)), got


def state_path_events(
    model: Model,
    states: np.ndarray,
    steps: pl.DataFrame,
    blame: Blame = Blame.CONNECTION,
    routes: CellRoutes | None = None,
) -> pl.DataFrame:
    """The traversals of one state sequence (events schema), times from ``steps``' dt_s."""
    return _single_path_events(model, routes or CellRoutes(model), states, steps, blame)


def all_true_events(dp: DataPaths, blame: Blame = Blame.CONNECTION) -> list[pl.DataFrame]:
    """true_events of every trace with the truth channel, in trace order, read from the
    compacted layer a chunk of one leaf at a time."""
    return [
        state_path_events(model, got["truth"]["state"].to_numpy(), got["steps"], blame)
        for model, got in truth_rows(dp)
    ]


def match(recovered: pl.DataFrame, truth: pl.DataFrame) -> pl.DataFrame:
    """Recovered traversals with their matched true weight (schema ``recoveries`` less method)."""
    rec = recovered.filter(pl.col("kind") == "traversal")
    tru = truth.filter(pl.col("kind") == "traversal")
    pairs: list[tuple[int, int, int]] = []  # (overlap ns, recovered row, true row)
    t_by_arc: dict[int, list[tuple[int, int, int]]] = {}
    for j, (arc, lo, hi) in enumerate(tru.select("arc", "entry_ns", "exit_ns").iter_rows()):
        t_by_arc.setdefault(arc, []).append((j, lo, hi))
    for i, (arc, lo, hi) in enumerate(rec.select("arc", "entry_ns", "exit_ns").iter_rows()):
        for j, tlo, thi in t_by_arc.get(arc, []):
            ov = min(hi, thi) - max(lo, tlo)
            if ov > 0:
                pairs.append((ov, i, j))
    pairs.sort(key=lambda p: (-p[0], p[1], p[2]))
    used_r: dict[int, int] = {}
    used_t: set[int] = set()
    for _, i, j in pairs:
        if i not in used_r and j not in used_t:
            used_r[i] = j
            used_t.add(j)
    tw = tru["weight"].to_list()
    true_weight = [tw[used_r[i]] if i in used_r else None for i in range(rec.height)]
    return pl.DataFrame(
        {
            "arc": rec["arc"],
            "entry_step": rec["entry_step"],
            "exit_step": rec["exit_step"],
            "weight": rec["weight"],
            "true_weight": pl.Series(true_weight, dtype=pl.Float64),
            "matched": pl.Series([i in used_r for i in range(rec.height)], dtype=pl.Boolean),
        }
    )


def trace_recovery(
    dp: DataPaths,
    trace: str,
    blame: Blame = Blame.CONNECTION,
    rows: Mapping[str, pl.DataFrame] | None = None,
) -> dict[str, Any] | None:
    """Scores of one trace per method, and its recoveries partition; None without truth.

    ``rows``: the trace's traces, steps, truth, beliefs and events rows already read (from the
    compacted layer, declared columns); else its staging partitions are read.
    """

    def read(table: str) -> pl.DataFrame:
        if rows is not None:
            return rows[table]
        got: pl.DataFrame = tables.read_partition(table, getattr(dp, table), trace)
        return got

    m = read_manifest(dp, "traversals", trace)
    if m is None or not m.usable:
        return None
    row = read("traces").row(0, named=True)
    if not row["has_truth"]:
        return None
    model = row_model(dp, row)
    routes = CellRoutes(model)
    steps = read("steps")
    truth_states = read("truth")["state"].to_numpy()
    truth = _single_path_events(model, routes, truth_states, steps, blame)
    beliefs = read("beliefs")
    events = read("events")
    recovered = {
        "viterbi": events,
        "viterbi_majority": events.filter(pl.col("support_share") >= MAJORITY),
        "naive": _single_path_events(
            model, routes, naive_states(beliefs, steps.height), steps, blame
        ),
    }
    frames = []
    scores: dict[str, Any] = {"trace": trace, "true": int((truth["kind"] == "traversal").sum())}
    for method in METHODS:
        got = match(recovered[method], truth)
        frames.append(got.with_columns(pl.lit(method).alias("method")))
        err = (
            got.filter(pl.col("matched"))
            .select(
                ((pl.col("weight") - pl.col("true_weight")).abs() / pl.col("true_weight")).alias(
                    "e"
                )
            )["e"]
            .to_list()
        )
        scores[method] = {
            "recovered": got.height,
            "matched": int(got["matched"].sum()),
            "errors": err,
        }
    table = pl.concat(frames).select(
        "method", "arc", "entry_step", "exit_step", "weight", "true_weight", "matched"
    )
    tables.write_partition("recoveries", dp.recoveries, trace, table)
    return scores


CHUNK = 50  # traces a worker reads from the compacted layer at once
_READ = ("traces", "steps", "truth", "beliefs", "events")


def _chunk_rows(
    files: dict[str, Path], chunk: list[str], names: tuple[str, ...]
) -> dict[str, dict[str, pl.DataFrame]]:
    """Per trace of the chunk, its rows of each table (declared columns) from one leaf."""
    by_trace: dict[str, dict[str, pl.DataFrame]] = {t: {} for t in chunk}
    for table in names:
        got = pl.from_arrow(compact.read_rows(files, table, chunk))
        assert isinstance(got, pl.DataFrame)
        empty = tables.empty(table)
        for trace in chunk:
            part = got.filter(pl.col("trace") == trace).drop("trace")
            by_trace[trace][table] = part.cast(empty.schema) if part.height else empty
    return by_trace


def _worker(args: tuple[DataPaths, dict[str, Path], list[str]]) -> list[dict[str, Any]]:
    """trace_recovery of some traces of one leaf, their rows read from its segments at once."""
    dp, files, chunk = args
    out: list[dict[str, Any]] = []
    for trace, rows in _chunk_rows(files, chunk, _READ).items():
        if rows["traces"].height == 0:
            continue
        scores = trace_recovery(dp, trace, rows=rows)
        if scores is not None:
            out.append(scores)
    return out


def _summarise(per_trace: list[dict[str, Any]]) -> dict[str, Any]:
    """Precision, recall, F1 and median relative weight error per method over all traces."""
    out: dict[str, Any] = {
        "traces": len(per_trace),
        "true_traversals": sum(s["true"] for s in per_trace),
    }
    for method in METHODS:
        rec = sum(s[method]["recovered"] for s in per_trace)
        hit = sum(s[method]["matched"] for s in per_trace)
        true = out["true_traversals"]
        errs = [e for s in per_trace for e in s[method]["errors"]]
        p = hit / rec if rec else 0.0
        r = hit / true if true else 0.0
        out[method] = {
            "recovered": rec,
            "matched": hit,
            "precision": round(p, 4),
            "recall": round(r, 4),
            "f1": round(2 * p * r / (p + r), 4) if p + r else 0.0,
            "median_weight_error": round(statistics.median(errs), 4) if errs else None,
            "p90_weight_error": round(float(np.quantile(errs, 0.9)), 4) if errs else None,
        }
    return out


def evaluate_recovery(dp: DataPaths, out: Path | None = None, jobs: int = 1) -> dict[str, Any]:
    """Score every trace with truth; write the report to ``out`` (JSON) when given."""
    from pipeline.wiring.run import compact_tables

    compact_tables(dp, jobs, progress=False)  # it reads the compacted layer: bring it up to date
    t0 = time.perf_counter()
    work = [
        (dp, files, traces[i : i + CHUNK])
        for files, traces in compact.leaves(dp)
        for i in range(0, len(traces), CHUNK)
    ]
    per_trace = [r for rs in parallel_map(_worker, work, jobs) for r in rs]
    compact_tables(dp, jobs, progress=False)  # the recoveries table is read through it
    report = {
        "dataset": str(dp.root),
        **_summarise(per_trace),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(f"evaluated {len(per_trace)} traces with truth in {report['seconds']} s", file=sys.stderr)
    if out is not None:
        write_json(out, report)
    return report


def _evidence_worker(args: tuple[DataPaths, str, str]) -> dict[str, Any] | None:
    """Scores of one bag trace with its Viterbi paths recomputed under another evidence."""
    from pipeline.stages.viterbi import runs_to_all_states, viterbi_paths
    from pipeline.wiring.run import Settings

    dp, trace, mode = args
    row = trace_row(dp, trace)
    steps = tables.read_partition("steps", dp.steps, trace)
    if not row["has_truth"] or not bool((steps["observation"] == -1).all()):
        return None  # only bags (no sonar) with the truth channel
    model = trace_model(dp, trace)
    routes = CellRoutes(model)
    beliefs = tables.read_partition("beliefs", dp.beliefs, trace)
    settings = Settings()
    runs = viterbi_paths(model, steps, beliefs, settings.threshold, evidence=mode)
    paths = runs_to_all_states(runs)
    events = runs_events(model, routes, runs, paths, steps, settings.blame)
    truth_states = tables.read_partition("truth", dp.truth, trace)["state"].to_numpy()
    truth = _single_path_events(model, routes, truth_states, steps, settings.blame)
    scores: dict[str, Any] = {"trace": trace, "true": int((truth["kind"] == "traversal").sum())}
    recovered = {
        "viterbi": events,
        "viterbi_majority": events.filter(pl.col("support_share") >= MAJORITY),
        "naive": _single_path_events(
            model, routes, naive_states(beliefs, steps.height), steps, settings.blame
        ),
    }
    for method in METHODS:
        got = match(recovered[method], truth)
        err = (
            got.filter(pl.col("matched"))
            .select((pl.col("weight") - pl.col("true_weight")).abs() / pl.col("true_weight"))
            .to_series()
            .to_list()
        )
        scores[method] = {"recovered": got.height, "matched": int(got["matched"].sum()),
                          "errors": err}  # fmt: skip
    return scores


def evidence_study(dp: DataPaths, modes: tuple[str, ...], jobs: int = 1) -> dict[str, Any]:
    """Recovery on a dataset's bags (steps without sonar, with truth) under each evidence mode
    of the Viterbi recursion (viterbi.EVIDENCE_MODES), the tables left as they are."""
    out: dict[str, Any] = {}
    for mode in modes:
        work = [(dp, t, mode) for t in ingested_traces(dp)]
        per_trace = [r for r in parallel_map(_evidence_worker, work, jobs) if r is not None]
        out[mode] = _summarise(per_trace)
        print(
            f"evidence {mode}: viterbi F1 {out[mode]['viterbi']['f1']}, median weight error "
            f"{out[mode]['viterbi']['median_weight_error']}",
            file=sys.stderr,
        )
    return out


def noise_curve(
    root: Path, recipe: Recipe, scales: tuple[float, ...], traces: int, jobs: int = 1
) -> list[dict[str, Any]]:
    """Recovery accuracy against noise: the recipe's first ``traces`` runs simulated with the
    noise model scaled by each factor (sensor false readings and dead-reckoning error), each
    into ``root/noise-<scale>``, processed and scored."""
    from dataclasses import replace

    from pipeline.model.datasets import run_spec
    from pipeline.wiring.run import Settings, process_traces, simulate_runs

    out = []
    for scale in scales:
        dp = DataPaths(root / f"noise-{scale:g}")
        todo = [replace(run_spec(recipe, i), noise_scale=scale) for i in range(traces)]
        todo = [r for r in todo if not (dp.raw / f"{r.trace}.mcap").exists()]
        simulate_runs(todo, dp.raw, jobs)
        process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), jobs=jobs, progress=False)
        report = evaluate_recovery(dp, jobs=jobs)
        out.append(
            {
                "noise_scale": scale,
                **{k: report[k] for k in ("traces", "true_traversals", *METHODS)},
            }
        )
    return out
