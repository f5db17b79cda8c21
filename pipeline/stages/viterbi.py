"""Most likely Markov paths through an execution trace (Haigh & Veloso, sections 3.1 and 3.3).

A trace has steps k = 0..T-1. Step 0 is a stop (no motion) followed by observation o_0, and the
logged belief b_0 is the posterior after o_0. At step k >= 1 action a_k moves the robot
(`P(s_k | s_{k-1}, a_k) = Model.trans[a_k][s_{k-1}, s_k]`) and then o_k is observed with likelihood
Model.obs_lik[s_k, o_k]. Viterbi in log space:

    delta_0(s) = log b_0(s)  (log FLOOR_PROB for states absent from the sparse b_0)
    delta_k(s) = max_{s'} [delta_{k-1}(s') + log T_{a_k}(s', s)] + log O(o_k | s)

One forward pass (a numba kernel over the predecessor CSR of each action) stores a uint8
backpointer per step and state: the index of the best predecessor in that state's predecessor
list. Ties go to the predecessor with the smallest state id. Paths are then back-tracked, each in
O(end step), from every step whose logged most likely state has probability above a threshold and
from the last step (section 3.3: many high-probability end points, not one), and stored as runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import polars as pl
from numba import njit

from pipeline.core.errors import SchemaError
from pipeline.formats.rosbag.config import EVIDENCE_MODES
from pipeline.model.pomdp import N_OBS, Model

DEFAULT_THRESHOLD = 0.6  # a step is an end point when its most likely state has prob > this
FLOOR_PROB = 1e-12  # start probability of states absent from the sparse b_0: never impossible
LOG_FLOOR = math.log(FLOOR_PROB)
BELIEF_THRESHOLD = 1e-4  # the logging contract: states at or below this are dropped from b_k
N_ACTIONS = 4

RUNS_SCHEMA: dict[str, type[pl.DataType]] = {
    "path": pl.Int32,
    "end_step": pl.Int32,
    "end_prob": pl.Float64,
    "log_prob": pl.Float64,
    "join_step": pl.Int32,
    "start_step": pl.Int32,
    "n_steps": pl.Int32,
    "state": pl.Int32,
}


@dataclass(frozen=True, eq=False)
class Predecessors:
    """Per-action predecessor CSR of one model (the transposes of Model.trans), stacked.

    Shapes: S states, A = 4 actions, E edges over all actions.
    ``ptr[a, s]:ptr[a, s + 1]`` indexes ``src`` / ``logp`` (absolute offsets into the stacked
    arrays); ``src`` is sorted ascending within each row.
    """

    model_hash: str
    ptr: np.ndarray  # (A, S + 1) int64
    src: np.ndarray  # (E,) int32, predecessor state s'
    logp: np.ndarray  # (E,) float64, log P(s | s', a)
    log_obs: np.ndarray  # (27, S) float64, log P(o | s), row per observation code for locality
    n_edges: np.ndarray  # (A,) int64, edges per action: the relaxations of one step

    @property
    def n_states(self) -> int:
        return int(self.ptr.shape[1] - 1)


@dataclass(frozen=True, eq=False)
class Trellis:
    """The result of one Viterbi forward pass over T steps.

    ``backptr[k, s]`` (k >= 1) is the index of the best predecessor of s within
    ``pred.src[pred.ptr[actions[k], s]:...]``; row 0 is unused. ``probe_delta[k]`` is
    delta_k(probe_states[k]) where a probe was asked for, NaN elsewhere. ``delta`` holds every
    step's delta (T, S) only when asked for (it costs 8 T S bytes).
    """

    pred: Predecessors
    actions: np.ndarray  # (T,) int64
    backptr: np.ndarray  # (T, S) uint8
    final_delta: np.ndarray  # (S,) float64, delta at step T - 1
    probe_delta: np.ndarray  # (T,) float64
    delta: np.ndarray | None  # (T, S) float64 or None

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])


_PRED_CACHE: dict[str, Predecessors] = {}


def predecessors(model: Model) -> Predecessors:
    """The predecessor CSR of every action of ``model`` with log probabilities (memoised by hash)."""
    if model.hash not in _PRED_CACHE:
        _PRED_CACHE[model.hash] = _build_predecessors(model)
    return _PRED_CACHE[model.hash]


def _build_predecessors(model: Model) -> Predecessors:
    S = model.n_states
    ptrs, srcs, logps, n_edges = [], [], [], []
    offset = 0
    for a in range(N_ACTIONS):
        t = model.trans[a].T.tocsr()
        t.sum_duplicates()
        t.sort_indices()  # smallest predecessor first: the tie rule
        t.eliminate_zeros()
        degree = np.diff(t.indptr)
        if degree.max(initial=0) > np.iinfo(np.uint8).max:
            raise ValueError(
                f"model {model.hash}: action {a} has a state with "
                f"{degree.max()} predecessors, more than a uint8 backpointer holds"
            )
        ptrs.append(t.indptr.astype(np.int64) + offset)
        srcs.append(t.indices.astype(np.int32))
        logps.append(np.log(t.data.astype(np.float64)))
        n_edges.append(t.nnz)
        offset += t.nnz
    with np.errstate(divide="ignore"):  # a zero likelihood is log 0 = -inf: impossible
        log_obs = np.ascontiguousarray(np.log(model.obs_lik.T.astype(np.float64)))
    assert log_obs.shape == (N_OBS, S)
    return Predecessors(
        model_hash=model.hash,
        ptr=np.ascontiguousarray(np.stack(ptrs)),
        src=np.concatenate(srcs),
        logp=np.concatenate(logps),
        log_obs=log_obs,
        n_edges=np.array(n_edges, dtype=np.int64),
    )


def start_delta(n_states: int, b0_states: np.ndarray, b0_probs: np.ndarray) -> np.ndarray:
    """delta_0 (S,) float64: log b_0, with log FLOOR_PROB for states absent from the sparse b_0."""
    states = np.asarray(b0_states, dtype=np.int64)
    probs = np.asarray(b0_probs, dtype=np.float64)
    if states.shape != probs.shape or states.ndim != 1:
        raise ValueError(f"b0_states {states.shape} and b0_probs {probs.shape} must be equal 1-D")
    if states.size and (states.min() < 0 or states.max() >= n_states):
        raise ValueError(f"b0 state out of range 0..{n_states - 1}")
    if np.any(probs < 0) or not np.all(np.isfinite(probs)):
        raise ValueError("b0 probabilities must be finite and >= 0")
    delta = np.full(n_states, LOG_FLOOR)
    with np.errstate(divide="ignore"):
        delta[states] = np.maximum(np.log(probs), LOG_FLOOR)
    return delta


@njit(cache=True, nogil=True)
def _forward(  # type: ignore[no-untyped-def]
    ptr,
    src,
    logp,
    log_obs,
    actions,
    observations,
    delta0,
    probe_states,
    keep,
    backptr,
    probe_delta,
    delta_all,
):
    """Max-plus recursion over steps 1..T-1; fills backptr, probe_delta, delta_all (if keep)."""
    T = actions.shape[0]
    S = delta0.shape[0]
    prev = delta0.copy()
    cur = np.empty(S, dtype=np.float64)
    if keep:
        delta_all[0, :] = prev
    if T > 0 and probe_states[0] >= 0:
        probe_delta[0] = prev[probe_states[0]]
    for k in range(1, T):
        a = actions[k]
        lo_obs = log_obs[observations[k]]
        row = ptr[a]
        bp = backptr[k]
        lo = row[0]
        for s in range(S):
            hi = row[s + 1]
            if hi > lo:
                best = prev[src[lo]] + logp[lo]
                arg = 0
                for j in range(lo + 1, hi):
                    v = prev[src[j]] + logp[j]
                    if v > best:  # strict: the first (smallest) predecessor wins a tie
                        best = v
                        arg = j - lo
            else:  # no predecessor under this action: unreachable
                best = -np.inf
                arg = 0
            cur[s] = best + lo_obs[s]
            bp[s] = arg
            lo = hi
        prev, cur = cur, prev
        if keep:
            delta_all[k, :] = prev
        if probe_states[k] >= 0:
            probe_delta[k] = prev[probe_states[k]]
    return prev


@njit(cache=True, nogil=True)
def _forward_evidence(  # type: ignore[no-untyped-def]
    ptr,
    src,
    logp,
    ev_ptr,
    ev_state,
    ev_logp,
    ev_floor,
    actions,
    delta0,
    probe_states,
    keep,
    backptr,
    probe_delta,
    delta_all,
):
    """_forward with per-step sparse evidence: log e_k(s) = ev_logp for the listed states of
    step k (ev_ptr[k]:ev_ptr[k + 1]), ev_floor for every other state."""
    T = actions.shape[0]
    S = delta0.shape[0]
    prev = delta0.copy()
    cur = np.empty(S, dtype=np.float64)
    if keep:
        delta_all[0, :] = prev
    if T > 0 and probe_states[0] >= 0:
        probe_delta[0] = prev[probe_states[0]]
    for k in range(1, T):
        a = actions[k]
        row = ptr[a]
        bp = backptr[k]
        lo = row[0]
        for s in range(S):
            hi = row[s + 1]
            if hi > lo:
                best = prev[src[lo]] + logp[lo]
                arg = 0
                for j in range(lo + 1, hi):
                    v = prev[src[j]] + logp[j]
                    if v > best:
                        best = v
                        arg = j - lo
            else:
                best = -np.inf
                arg = 0
            cur[s] = best + ev_floor
            bp[s] = arg
            lo = hi
        for j in range(ev_ptr[k], ev_ptr[k + 1]):
            cur[ev_state[j]] += ev_logp[j] - ev_floor
        prev, cur = cur, prev
        if keep:
            delta_all[k, :] = prev
        if probe_states[k] >= 0:
            probe_delta[k] = prev[probe_states[k]]
    return prev


@dataclass(frozen=True, eq=False)
class Evidence:
    """Per-step sparse evidence in log space: step k lists ``state[ptr[k]:ptr[k + 1]]`` with
    ``logp``; every other state has ``floor``. Shapes: ptr (T + 1,), state and logp (E,)."""

    ptr: np.ndarray
    state: np.ndarray
    logp: np.ndarray
    floor: float


# What stands as evidence where steps carry no sonar observation (ROS 2 bags):
#   belief   log b_k(s), floor EVIDENCE_FLOOR for states the logged belief left out (default)
#   hard     log b_k(s), floor FLOOR_PROB (a path must stay inside the logged beliefs)
#   tempered 0.5 log b_k(s): half the weight, the motion model counts for more
#   flat     none: dead reckoning through the motion model between the confident end steps
EVIDENCE_FLOOR = 1e-6


def belief_evidence(beliefs: pl.DataFrame, n_steps: int, mode: str = "belief") -> Evidence:
    """The evidence of each step from the logged beliefs (sorted by step, state)."""
    if mode not in EVIDENCE_MODES:
        raise ValueError(f"evidence {mode!r} not one of {EVIDENCE_MODES}")
    step = beliefs["step"].to_numpy().astype(np.int64)
    ptr = np.zeros(n_steps + 1, dtype=np.int64)
    np.cumsum(np.bincount(step, minlength=n_steps), out=ptr[1:])
    state = beliefs["state"].to_numpy().astype(np.int64)
    prob = beliefs["prob"].to_numpy().astype(np.float64)
    if mode == "flat":
        return Evidence(np.zeros(n_steps + 1, dtype=np.int64), state[:0], prob[:0], 0.0)
    floor = FLOOR_PROB if mode == "hard" else EVIDENCE_FLOOR
    logp = np.log(np.maximum(prob, floor))
    lf = math.log(floor)
    if mode == "tempered":
        logp, lf = 0.5 * logp, 0.5 * lf
    return Evidence(ptr, state, logp, lf)


def trellis(
    model: Model,
    actions: np.ndarray,
    observations: np.ndarray,
    b0_states: np.ndarray,
    b0_probs: np.ndarray,
    *,
    probe_states: np.ndarray | None = None,
    keep_delta: bool = False,
    evidence: Evidence | None = None,
) -> Trellis:
    """Run the Viterbi forward pass over T steps (actions, observations: (T,) ints; action 0 unused).

    ``probe_states`` (T,) int, -1 = none: record delta_k at that state (the log-probability of the
    path that ends there). ``keep_delta`` keeps every step's delta (8 T S bytes: tests, small T).
    ``evidence`` replaces the observation likelihoods (observations are then ignored).
    """
    pred = predecessors(model)
    S = pred.n_states
    acts = np.ascontiguousarray(actions, dtype=np.int64)
    obs = np.ascontiguousarray(observations, dtype=np.int64)
    T = acts.shape[0]
    if acts.ndim != 1 or obs.shape != acts.shape:
        raise ValueError(f"actions {acts.shape} and observations {obs.shape} must be equal 1-D")
    if T and (acts.min() < 0 or acts.max() >= N_ACTIONS):
        raise ValueError(f"action out of range 0..{N_ACTIONS - 1}")
    if evidence is None and T and (obs.min() < 0 or obs.max() >= N_OBS):
        raise ValueError(f"observation out of range 0..{N_OBS - 1}")
    probes = (
        np.full(T, -1, dtype=np.int64)
        if probe_states is None
        else np.ascontiguousarray(probe_states, dtype=np.int64)
    )
    if probes.shape != (T,) or (T and probes.max() >= S):
        raise ValueError(f"probe_states must be (T,) = ({T},) with values < {S}")
    delta0 = start_delta(S, b0_states, b0_probs)
    backptr = np.zeros((T, S), dtype=np.uint8)
    probe_delta = np.full(T, np.nan)
    delta_all = np.empty((T, S) if keep_delta else (0, S), dtype=np.float64)
    if evidence is not None:
        if evidence.ptr.shape != (T + 1,):
            raise ValueError(f"evidence must cover ({T},) steps")
        final = _forward_evidence(
            pred.ptr,
            pred.src,
            pred.logp,
            np.ascontiguousarray(evidence.ptr, dtype=np.int64),
            np.ascontiguousarray(evidence.state, dtype=np.int64),
            np.ascontiguousarray(evidence.logp, dtype=np.float64),
            float(evidence.floor),
            acts,
            delta0,
            probes,
            keep_delta,
            backptr,
            probe_delta,
            delta_all,
        )
    else:
        final = _forward(
            pred.ptr,
            pred.src,
            pred.logp,
            pred.log_obs,
            acts,
            obs,
            delta0,
            probes,
            keep_delta,
            backptr,
            probe_delta,
            delta_all,
        )
    return Trellis(
        pred=pred,
        actions=acts,
        backptr=backptr,
        final_delta=final,
        probe_delta=probe_delta,
        delta=delta_all if keep_delta else None,
    )


@njit(cache=True, nogil=True)
def _backtrack_many(ptr, src, actions, backptr, ends, end_states, offsets, out):  # type: ignore[no-untyped-def]
    """Back-track each (end step, end state) into out[offsets[i]:offsets[i] + ends[i] + 1].

    A path is a function of its (step, state) at any step, so once path i meets path i - 1 the
    rest is copied from it (contiguous) instead of followed through the backpointers (a cache
    miss per step). Returns -1 on success, else the index of the first path that met a state
    with no predecessor.
    """
    for i in range(ends.shape[0]):
        base = offsets[i]
        s = end_states[i]
        out[base + ends[i]] = s
        pbase = offsets[i - 1] if i > 0 else 0
        pend = ends[i - 1] if i > 0 else -1
        k = ends[i]
        while k > 0:
            row = ptr[actions[k]]
            j = row[s] + backptr[k, s]
            if j >= row[s + 1]:
                return i
            s = src[j]
            k -= 1
            out[base + k] = s
            if k <= pend and out[pbase + k] == s:
                out[base : base + k] = out[pbase : pbase + k]
                break
    return -1


def backtrack_many(trellis: Trellis, ends: np.ndarray, end_states: np.ndarray) -> np.ndarray:
    """The paths from several (end step, end state) pairs, concatenated: sum(ends + 1) int32."""
    e = np.ascontiguousarray(ends, dtype=np.int64)
    st = np.ascontiguousarray(end_states, dtype=np.int64)
    if e.shape != st.shape or e.ndim != 1:
        raise ValueError("ends and end_states must be equal 1-D arrays")
    if e.size and (e.min() < 0 or e.max() >= trellis.n_steps):
        raise ValueError(f"end step out of range 0..{trellis.n_steps - 1}")
    if st.size and (st.min() < 0 or st.max() >= trellis.pred.n_states):
        raise ValueError(f"end state out of range 0..{trellis.pred.n_states - 1}")
    offsets = np.zeros(e.size, dtype=np.int64)
    np.cumsum(e[:-1] + 1, out=offsets[1:])
    out = np.empty(int((e + 1).sum()), dtype=np.int32)
    p = trellis.pred
    bad = _backtrack_many(p.ptr, p.src, trellis.actions, trellis.backptr, e, st, offsets, out)
    if bad >= 0:
        raise ValueError(
            f"path from step {e[bad]} state {st[bad]} reaches a state with no "
            "predecessor under its action (impossible under the model)"
        )
    return out


def backtrack(trellis: Trellis, end_step: int, end_state: int) -> np.ndarray:
    """The most likely path (end_step + 1,) int32 of states at steps 0..end_step ending in end_state."""
    return backtrack_many(trellis, np.array([end_step]), np.array([end_state]))


def end_steps(max_prob: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """Steps (int64, ascending) to back-track from: max_prob[k] > threshold, and always the last."""
    mp = np.asarray(max_prob, dtype=np.float64)
    if mp.size == 0:
        return np.zeros(0, dtype=np.int64)
    chosen = mp > threshold
    chosen[-1] = True
    return np.flatnonzero(chosen).astype(np.int64)


def belief_modes(
    beliefs: pl.DataFrame, n_steps: int, n_states: int, origin: str = "<beliefs>"
) -> tuple[np.ndarray, np.ndarray]:
    """Per step the most likely state (T,) int64 (smallest on ties) and its prob (T,) float64."""
    _require(beliefs, ("step", "state", "prob"), origin)
    step = beliefs["step"].to_numpy().astype(np.int64)
    state = beliefs["state"].to_numpy().astype(np.int64)
    prob = beliefs["prob"].to_numpy().astype(np.float64)
    if step.size == 0:
        raise SchemaError(f"{origin}: no belief rows")
    order_ok = np.all((np.diff(step) > 0) | ((np.diff(step) == 0) & (np.diff(state) > 0)))
    if not order_ok:
        raise SchemaError(f"{origin}: beliefs not sorted by (step, state) without duplicates")
    if state.min() < 0 or state.max() >= n_states:
        raise SchemaError(f"{origin}: belief state out of range 0..{n_states - 1}")
    if not np.all(np.isfinite(prob)) or prob.min() < 0:
        raise SchemaError(f"{origin}: belief probabilities must be finite and >= 0")
    starts = np.flatnonzero(np.r_[True, np.diff(step) > 0])
    if starts.size != n_steps or step[0] != 0 or step[-1] != n_steps - 1:
        raise SchemaError(f"{origin}: beliefs must cover every step 0..{n_steps - 1}")
    gmax = np.maximum.reduceat(prob, starts)
    group = np.repeat(np.arange(n_steps), np.diff(np.r_[starts, step.size]))
    hits = np.flatnonzero(prob == gmax[group])
    _, first = np.unique(group[hits], return_index=True)
    return state[hits[first]], gmax


def runs_from_paths(
    paths: np.ndarray, ends: np.ndarray, first: np.ndarray | None = None
) -> tuple[np.ndarray, ...]:
    """Run-length encode concatenated paths: (path, start_step, n_steps, state) per run.

    ``first[i]`` (default 0) is the first step of path i that is encoded; earlier steps are
    left out (they are shared with the previous path).
    """
    lengths = ends.astype(np.int64) + 1
    path_id = np.repeat(np.arange(ends.size, dtype=np.int64), lengths)
    step = np.arange(paths.size, dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    if first is not None:
        keep = step >= np.repeat(first.astype(np.int64), lengths)
        paths, path_id, step = paths[keep], path_id[keep], step[keep]
    new = np.ones(paths.size, dtype=bool)
    new[1:] = (paths[1:] != paths[:-1]) | (path_id[1:] != path_id[:-1])
    starts = np.flatnonzero(new)
    n = np.diff(np.r_[starts, paths.size])
    return path_id[starts], step[starts], n, paths[starts]


def join_steps(paths: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Per path the last step up to which it equals the previous path (-1: nothing shared).

    Back-tracks through one trellis that agree at some step agree at every earlier step, so
    the shared part is always a prefix.
    """
    lengths = ends.astype(np.int64) + 1
    offsets = np.r_[0, np.cumsum(lengths)[:-1]]
    out = np.full(ends.size, -1, dtype=np.int64)
    for i in range(1, ends.size):
        m = int(min(lengths[i], lengths[i - 1]))
        a = paths[offsets[i] : offsets[i] + m]
        b = paths[offsets[i - 1] : offsets[i - 1] + m]
        differ = np.flatnonzero(a != b)
        out[i] = (int(differ[0]) if differ.size else m) - 1
    return out


def viterbi_paths(
    model: Model,
    steps: pl.DataFrame,
    beliefs: pl.DataFrame,
    threshold: float = DEFAULT_THRESHOLD,
    origin: str = "<trace>",
    evidence: str = "belief",
) -> pl.DataFrame:
    """The most likely paths of one trace as runs (RUNS_SCHEMA), sorted by (path, start_step).

    Steps with observations are scored by the sonar model; a trace whose steps carry none
    (every observation -1: a ROS 2 bag) takes its logged beliefs as evidence (``evidence``:
    one of EVIDENCE_MODES).

    One path per end step (``end_steps`` of the logged beliefs' max prob), numbered 0.. in step
    order, covering steps 0..end_step. A path that equals the previous one up to ``join_step``
    stores only its runs after that step, so the table grows with the trace, not its square.
    ``origin`` names the trace in errors.
    """
    _require(steps, ("step", "action", "observation"), origin)
    T = steps.height
    if T == 0:
        raise SchemaError(f"{origin}: no steps")
    if not np.array_equal(steps["step"].to_numpy(), np.arange(T)):
        raise SchemaError(f"{origin}: steps must be 0..{T - 1}, sorted, without gaps")
    actions = steps["action"].to_numpy().astype(np.int64)
    observations = steps["observation"].to_numpy().astype(np.int64)
    if actions.min() < 0 or actions.max() >= N_ACTIONS:
        raise SchemaError(f"{origin}: action out of range 0..{N_ACTIONS - 1}")
    no_sonar = bool((observations == -1).all())
    if not no_sonar and (observations.min() < 0 or observations.max() >= N_OBS):
        raise SchemaError(f"{origin}: observation out of range 0..{N_OBS - 1}")
    S = model.n_states
    mode_state, mode_prob = belief_modes(beliefs, T, S, origin)
    ev = belief_evidence(beliefs, T, evidence) if no_sonar else None
    ends = end_steps(mode_prob, threshold)
    if no_sonar and ends.size > 1:
        # a bag's belief moves a little every AMCL update: end only where the most likely cell
        # holds for the next step too, not on a flicker between neighbouring cells (a path
        # forced to end on one invents a hop between them)
        cell = model.state_cell[mode_state]
        settled = np.r_[cell[:-1] == cell[1:], True]
        ends = ends[settled[ends]]
    end_states = mode_state[ends]
    probes = np.full(T, -1, dtype=np.int64)
    probes[ends] = end_states
    b0 = beliefs.filter(pl.col("step") == 0)
    tr = trellis(
        model,
        actions,
        observations,
        b0["state"].to_numpy(),
        b0["prob"].to_numpy(),
        probe_states=probes,
        evidence=ev,
    )
    paths = backtrack_many(tr, ends, end_states)
    joins = join_steps(paths, ends)
    path_id, start, n, state = runs_from_paths(paths, ends, first=joins + 1)
    return pl.DataFrame(
        {
            "path": path_id.astype(np.int32),
            "end_step": ends[path_id].astype(np.int32),
            "end_prob": mode_prob[ends][path_id],
            "log_prob": tr.probe_delta[ends][path_id],
            "join_step": joins[path_id].astype(np.int32),
            "start_step": start.astype(np.int32),
            "n_steps": n.astype(np.int32),
            "state": state.astype(np.int32),
        },
        schema=RUNS_SCHEMA,
    )


def runs_to_states(runs: pl.DataFrame, path: int) -> np.ndarray:
    """The per-step states (end_step + 1,) int32 of one path of a runs table."""
    pid = runs["path"].to_numpy()
    if path < 0 or not np.any(pid == path):
        raise SchemaError(f"runs: no path {path}")
    return runs_to_all_states(runs.filter(pl.col("path") <= path), what=f"runs: path {path}")[path]


def runs_to_all_states(runs: pl.DataFrame, what: str = "runs") -> list[np.ndarray]:
    """The per-step states of every path of a runs table, in path order (index = path id).

    ``runs`` must be sorted by (path, start_step), paths numbered 0.., as viterbi_paths writes.
    """
    if runs.height == 0:
        return []
    pid = runs["path"].to_numpy().astype(np.int64)
    if pid[0] != 0 or np.any((np.diff(pid) != 0) & (np.diff(pid) != 1)):
        raise SchemaError(f"{what}: paths must be numbered 0.. and sorted")
    bounds = np.r_[0, np.flatnonzero(np.diff(pid)) + 1, pid.size]
    start = runs["start_step"].to_numpy().astype(np.int64)
    n = runs["n_steps"].to_numpy().astype(np.int64)
    state = runs["state"].to_numpy().astype(np.int32)
    join = runs["join_step"].to_numpy().astype(np.int64)
    end = runs["end_step"].to_numpy().astype(np.int64)
    out: list[np.ndarray] = []
    for p in range(bounds.size - 1):
        lo, hi = bounds[p], bounds[p + 1]
        j = int(join[lo])
        follows = np.r_[j + 1, (start[lo:hi] + n[lo:hi])[:-1]]
        if (
            n[lo:hi].min() < 1
            or not np.array_equal(start[lo:hi], follows)
            or start[hi - 1] + n[hi - 1] != end[lo] + 1
            or (j >= 0 and (p == 0 or j >= out[-1].size))
        ):
            raise SchemaError(
                f"{what}: runs of path {p} do not tile steps "
                f"{j + 1}..{int(end[lo])} after its join step"
            )
        suffix = np.repeat(state[lo:hi], n[lo:hi])
        out.append(np.concatenate([out[-1][: j + 1], suffix]) if j >= 0 else suffix)
    return out


def _require(df: pl.DataFrame, cols: tuple[str, ...], origin: str) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise SchemaError(f"{origin}: missing columns {missing}")
