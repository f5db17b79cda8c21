"""Benchmark of the Viterbi stage at the exposition world's size (about 8,000 Markov states).

Run: .venv/bin/python bench/bench_viterbi.py [--hmm-steps 100] [--steps 10000]
(hmmlearn needs ~0.75 s per step and ~1.2 GB at S ~ 8,000: about 80 s at the default.)

(1) our Viterbi vs hmmlearn's (dense S x S) on one forward-only stretch: same path, speed ratio
    (target >= 300x);
(2) edge relaxations per second of the forward kernel over a long mixed-action trace (target
    >= 200 M/s on one core), next to a vectorised NumPy max-plus step on the same data;
(3) back-tracking from many end steps vs one forward pass, and the whole stage end to end.
Uses datasets/worlds/exposition.yaml when it exists, else a synthetic grid of corridors.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1]))  # tests.beliefs filters the run
from common import machine

from pipeline.core import paths
from pipeline.model.pomdp import FORWARD, LEFT, N_OBS, RIGHT, STOP, Model, compile_world
from pipeline.model.world import World, load_world, parse_world
from pipeline.stages import viterbi as vt
from tests.beliefs import filtered_beliefs, steps_frame


def grid_world_text(n: int = 10, spacing: int = 12) -> str:
    """A synthetic world: an n x n grid of junctions joined by corridors ``spacing`` m long."""
    nodes = [
        f"  - {{id: J{i}_{j}, x: {i * spacing}, y: {j * spacing}, kind: junction}}"
        for i in range(n)
        for j in range(n)
    ]
    arcs, aid = [], 1
    for i in range(n):
        for j in range(n):
            for di, dj in ((1, 0), (0, 1)):
                if i + di < n and j + dj < n:
                    arcs.append(
                        f"  - {{id: {aid}, from: J{i}_{j}, to: J{i + di}_{j + dj}, "
                        f"type: corridor, corridor: C{aid}}}"
                    )
                    aid += 1
    return "\n".join(
        [
            "name: synthetic-grid",
            "description: benchmark grid of corridors",
            "nodes:",
            *nodes,
            "arcs:",
            *arcs,
            "tasks: {kind: random, stops: [J0_0]}",
            "",
        ]
    )


def bench_world() -> World:
    if (paths.WORLDS / "exposition.yaml").exists():
        return load_world("exposition")
    return parse_world(grid_world_text(), "<synthetic grid>")


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """The fastest of ``repeat`` wall-clock timings of fn(), seconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def sample_trace(
    model: Model, n_steps: int, rng: np.random.Generator, forward_only: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True states, actions, observations (T,) from the model: mostly forward, turn at walls."""
    trans = [t.tocsr() for t in model.trans]
    s = 4 * int(rng.integers(model.n_cells)) + int(rng.integers(4))
    states, actions = [s], [STOP]
    for _ in range(1, n_steps):
        c, h = divmod(s, 4)
        if forward_only:
            a = FORWARD
        elif model.nbr[c, h] < 0:
            a = int(rng.choice([LEFT, RIGHT]))
        else:
            a = int(rng.choice(4, p=[0.85, 0.05, 0.05, 0.05]))
        lo, hi = trans[a].indptr[s], trans[a].indptr[s + 1]
        s = int(rng.choice(trans[a].indices[lo:hi], p=trans[a].data[lo:hi]))
        states.append(s)
        actions.append(a)
    st = np.array(states)
    cdf = np.cumsum(model.obs_lik[st], axis=1)
    obs = (rng.random(st.size)[:, None] > cdf).sum(axis=1).clip(0, N_OBS - 1)
    return st, np.array(actions), obs


def perturbed(model: Model, rng: np.random.Generator) -> Model:
    """Random forward-transition and observation probabilities on the same sparsity pattern.

    Uniform corridors give exact Viterbi ties, which two implementations may break differently;
    random probabilities make ties improbable, so that the paths can be compared exactly. The
    cost of either implementation does not depend on the values.
    """
    fwd = model.trans[FORWARD].tocsr(copy=True)
    fwd.data = rng.random(fwd.nnz) + 0.05
    fwd = sp.csr_matrix(sp.diags(1.0 / np.asarray(fwd.sum(axis=1)).ravel()) @ fwd)
    lik = rng.random(model.obs_lik.shape) + 0.05
    lik /= lik.sum(axis=1, keepdims=True)
    return replace(
        model, trans=(fwd, *model.trans[1:]), obs_lik=lik, hash=f"{model.hash}-perturbed"
    )


def vs_hmmlearn(model: Model, n_steps: int, rng: np.random.Generator) -> None:
    from hmmlearn.hmm import CategoricalHMM

    S = model.n_states
    noisy = perturbed(model, rng)
    _, _, obs = sample_trace(noisy, n_steps, rng, forward_only=True)
    prior = rng.random(S) + 0.1
    prior /= prior.sum()
    b0 = prior * noisy.obs_lik[:, obs[0]]
    z = float(b0.sum())
    acts = np.full(n_steps, FORWARD)
    acts[0] = STOP
    states = np.arange(S)

    def ours() -> np.ndarray:
        tr = vt.trellis(noisy, acts, obs, states, b0 / z)
        return vt.backtrack(tr, n_steps - 1, int(np.argmax(tr.final_delta)))

    ours()  # JIT / cache load and the predecessor CSR, outside the timing
    t_ours = best_of(ours, 5)
    path = ours()

    hmm = CategoricalHMM(n_components=S, n_features=N_OBS, init_params="", params="")
    hmm.startprob_ = prior
    hmm.transmat_ = noisy.trans[FORWARD].toarray()
    hmm.emissionprob_ = noisy.obs_lik
    t0 = time.perf_counter()
    _, theirs = hmm.decode(obs.reshape(-1, 1), algorithm="viterbi")
    t_hmm = time.perf_counter() - t0
    same = bool(np.array_equal(path, theirs))
    print(f"(1) forward-only stretch, S={S}, T={n_steps} (perturbed probabilities, no ties)")
    print(f"    ours (trellis + backtrack)  {t_ours * 1e3:10.2f} ms  (best of 5)")
    print(f"    hmmlearn decode (dense)     {t_hmm * 1e3:10.2f} ms  (one run)")
    print(f"    same path: {same};  speed ratio {t_hmm / t_ours:,.0f}x  (target >= 300x)")
    if not same:
        raise SystemExit("FAIL: paths differ from hmmlearn")


def numpy_step(
    prev: np.ndarray, ell_src: np.ndarray, ell_logp: np.ndarray, log_obs_row: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Baseline: one vectorised max-plus step over a padded (S, K) predecessor table."""
    scores = prev[ell_src] + ell_logp
    arg = np.argmax(scores, axis=1)
    best = np.take_along_axis(scores, arg[:, None], axis=1)[:, 0]
    return best + log_obs_row, arg.astype(np.uint8)


def padded_predecessors(pred: vt.Predecessors) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per action (S, K) predecessor states and log probs, padded with -inf (for the baseline)."""
    S = pred.n_states
    srcs, logps = [], []
    for a in range(vt.N_ACTIONS):
        row = pred.ptr[a]
        deg = np.diff(row)
        k = int(deg.max())
        src = np.zeros((S, k), dtype=np.int64)
        logp = np.full((S, k), -np.inf)
        for j in range(k):
            has = deg > j
            src[has, j] = pred.src[row[:-1][has] + j]
            logp[has, j] = pred.logp[row[:-1][has] + j]
        srcs.append(src)
        logps.append(logp)
    return srcs, logps


def relaxations(
    model: Model, n_steps: int, rng: np.random.Generator
) -> tuple[vt.Trellis, np.ndarray]:
    pred = vt.predecessors(model)
    truth, acts, obs = sample_trace(model, n_steps, rng)
    S = model.n_states
    b0s, b0p = np.array([truth[0]]), np.array([1.0])
    edges = int(pred.n_edges[acts[1:]].sum())

    vt.trellis(model, acts[:3], obs[:3], b0s, b0p)  # JIT / cache load
    holder: list[vt.Trellis] = []
    t_kernel = best_of(lambda: holder.append(vt.trellis(model, acts, obs, b0s, b0p)), 3)
    tr = holder[-1]

    n_np = min(n_steps, 400)
    ell_src, ell_logp = padded_predecessors(pred)
    delta = vt.start_delta(S, b0s, b0p)
    t0 = time.perf_counter()
    for k in range(1, n_np):
        delta, bp = numpy_step(delta, ell_src[acts[k]], ell_logp[acts[k]], pred.log_obs[obs[k]])
        if not np.array_equal(bp, tr.backptr[k]):
            raise SystemExit(f"FAIL: NumPy baseline backpointers differ at step {k}")
    t_np = time.perf_counter() - t0
    edges_np = int(pred.n_edges[acts[1:n_np]].sum())

    rate, rate_np = edges / t_kernel, edges_np / t_np
    print(
        f"(2) mixed-action trace, S={S}, T={n_steps}, {edges / (n_steps - 1):.0f} edges/step, "
        f"{edges / 1e6:.1f} M relaxations"
    )
    print(
        f"    numba kernel (trellis call)   {t_kernel * 1e3:9.1f} ms  "
        f"{rate / 1e6:8.0f} M relax/s  (target >= 200 M/s; best of 3)"
    )
    print(
        f"    NumPy vectorised step         {t_np * 1e3:9.1f} ms  "
        f"{rate_np / 1e6:8.1f} M relax/s  ({n_np} steps, same backpointers)"
    )
    print(
        f"    ratio kernel / NumPy {rate / rate_np:.0f}x;  backpointers "
        f"{tr.backptr.nbytes / 1e6:.0f} MB (uint8, T x S)"
    )
    return tr, truth


def end_to_end(model: Model, n_steps: int, rng: np.random.Generator) -> None:
    """The whole stage on a filtered trace: forward pass, back-tracks, runs table."""
    truth, acts, obs = sample_trace(model, n_steps, rng)
    S = model.n_states
    prior = np.full(S, 0.2 / S)
    prior[truth[0]] += 0.8
    beliefs = filtered_beliefs(model, prior, acts, obs)
    steps = steps_frame(acts, obs)
    b0 = beliefs.filter(pl.col("step") == 0)
    t_fwd = best_of(
        lambda: vt.trellis(model, acts, obs, b0["state"].to_numpy(), b0["prob"].to_numpy()), 3
    )
    holder: list[pl.DataFrame] = []
    t_all = best_of(lambda: holder.append(vt.viterbi_paths(model, steps, beliefs)), 3)
    runs = holder[-1]
    n_paths = runs["path"].n_unique()
    last = vt.runs_to_states(runs, n_paths - 1)
    print(
        f"    end to end (viterbi_paths), filtered trace T={n_steps}: {n_paths} paths, "
        f"{runs.height} runs, {t_all * 1e3:.1f} ms = {t_all / t_fwd:.1f} x one forward pass "
        f"({t_fwd * 1e3:.1f} ms); last path = truth on {np.mean(last == truth):.0%} of steps"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hmm-steps", type=int, default=100, help="stretch length for (1)")
    ap.add_argument("--steps", type=int, default=10000, help="mixed-action trace length for (2)")
    ap.add_argument("--trace-steps", type=int, default=1500, help="filtered trace length for (3)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    world = bench_world()
    t0 = time.perf_counter()
    model = compile_world(world)
    t_compile = time.perf_counter() - t0
    import numba

    print(f"{machine()}, numpy {np.__version__}, numba {numba.__version__}")
    print(
        f"world: {world.name}, {model.n_cells} cells, {model.n_states} states "
        f"(compiled in {t_compile:.1f} s); float64 log space"
    )
    vs_hmmlearn(model, args.hmm_steps, rng)
    tr, truth = relaxations(model, args.steps, rng)
    T = tr.n_steps
    t_fwd = best_of(
        lambda: vt.trellis(
            model, tr.actions, np.zeros(T, dtype=np.int64), np.array([0]), np.array([1.0])
        ),
        3,
    )
    print(f"(3) back-tracking on the T={T} trellis; one forward pass = {t_fwd * 1e3:.1f} ms")
    # End states at the true states (a stand-in for confident beliefs): successive paths meet
    # and the rest is copied; at random states they rarely meet: one backpointer per step.
    for label, pick in (
        ("true", lambda e: truth[e]),
        ("random", lambda e: rng.integers(0, model.n_states, e.size)),
    ):
        for every in (1, 10):
            ends = np.arange(every - 1, T, every, dtype=np.int64)
            states = pick(ends)
            t = best_of(lambda e=ends, s=states: vt.backtrack_many(tr, e, s), 3)  # type: ignore[misc]
            steps = int((ends + 1).sum())
            print(
                f"    {label:6s} end states, {ends.size:6d} end steps ({steps / 1e6:5.1f} M path "
                f"steps) {t * 1e3:8.1f} ms {t / steps * 1e9:6.2f} ns/step = "
                f"{t / t_fwd:5.2f} x forward"
            )
    t = best_of(lambda: vt.backtrack(tr, T - 1, 0), 5)
    print(f"    from the last step only: {t * 1e3:.3f} ms = {t / t_fwd:.4f} x forward")
    end_to_end(model, args.trace_steps, rng)


if __name__ == "__main__":
    main()
