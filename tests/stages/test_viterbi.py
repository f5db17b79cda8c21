"""Viterbi stage on the small world: traces sampled from the model, beliefs from a Bayes filter."""

from __future__ import annotations

import io
from dataclasses import dataclass, replace

import numpy as np
import polars as pl
import pytest
import scipy.sparse as sp
from hmmlearn.hmm import CategoricalHMM

from pipeline.core.errors import SchemaError
from pipeline.model.pomdp import FORWARD, LEFT, N_OBS, RIGHT, STOP, Model, compile_world
from pipeline.model.world import load_world
from pipeline.stages import viterbi as vt
from tests.beliefs import filtered_beliefs, steps_frame


@dataclass(frozen=True)
class Trace:
    states: np.ndarray  # (T,) true states
    steps: pl.DataFrame
    beliefs: pl.DataFrame


@pytest.fixture(scope="module")
def model() -> Model:
    return compile_world(load_world("wean-lobby"))


def sample_trace(model: Model, n_steps: int, seed: int) -> Trace:
    """A trace under the contract: step 0 stop, then mostly forward, turning at walls."""
    rng = np.random.default_rng(seed)
    trans = [t.tocsr() for t in model.trans]

    def move(s: int, a: int) -> int:
        lo, hi = trans[a].indptr[s], trans[a].indptr[s + 1]
        return int(rng.choice(trans[a].indices[lo:hi], p=trans[a].data[lo:hi]))

    s = 4 * int(rng.integers(model.n_cells)) + int(rng.integers(4))
    states, actions = [s], [STOP]
    for _ in range(1, n_steps):
        c, h = divmod(s, 4)
        if model.nbr[c, h] < 0:
            a = int(rng.choice([LEFT, RIGHT]))
        else:
            a = int(rng.choice(4, p=[0.85, 0.05, 0.05, 0.05]))
        s = move(s, a)
        states.append(s)
        actions.append(a)
    obs = [int(rng.choice(N_OBS, p=model.obs_lik[s])) for s in states]
    # The robot starts fairly sure of its pose: 0.8 on the truth, the rest spread evenly.
    prior = np.full(model.n_states, 0.2 / model.n_states)
    prior[states[0]] += 0.8
    return Trace(
        np.array(states),
        steps_frame(actions, obs),
        filtered_beliefs(model, prior, np.array(actions), np.array(obs)),
    )


def dense_log_trans(model: Model) -> list[np.ndarray]:
    with np.errstate(divide="ignore"):
        return [np.log(t.toarray()) for t in model.trans]


def dense_viterbi(
    model: Model, actions: np.ndarray, obs: np.ndarray, delta0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Reference: dense max-plus over all (s', s) pairs; deltas (T, S) and backpointers (T, S)."""
    logt = dense_log_trans(model)
    with np.errstate(divide="ignore"):
        logo = np.log(model.obs_lik)
    T, S = actions.size, model.n_states
    delta = np.empty((T, S))
    back = np.zeros((T, S), dtype=np.int64)
    delta[0] = delta0
    for k in range(1, T):
        scores = delta[k - 1][:, None] + logt[actions[k]]  # (from, to)
        back[k] = np.argmax(scores, axis=0)  # first maximum: smallest predecessor on ties
        delta[k] = scores[back[k], np.arange(S)] + logo[:, obs[k]]
    return delta, back


def dense_backtrack(back: np.ndarray, end: int, state: int) -> np.ndarray:
    path = np.empty(end + 1, dtype=np.int64)
    path[end] = state
    for k in range(end, 0, -1):
        path[k - 1] = back[k, path[k]]
    return path


def path_log_prob(model: Model, trace: Trace, path: np.ndarray) -> float:
    """log b_0(path[0]) (floored) + sum of log T + log O along the path."""
    b0 = trace.beliefs.filter(pl.col("step") == 0)
    delta0 = vt.start_delta(model.n_states, b0["state"].to_numpy(), b0["prob"].to_numpy())
    acts = trace.steps["action"].to_numpy()
    obs = trace.steps["observation"].to_numpy()
    total = float(delta0[path[0]])
    for k in range(1, path.size):
        total += float(np.log(model.trans[acts[k]][path[k - 1], path[k]]))
        total += float(np.log(model.obs_lik[path[k], obs[k]]))
    return total


@pytest.fixture(scope="module")
def trace(model: Model) -> Trace:
    return sample_trace(model, 240, seed=7)


@pytest.fixture(scope="module")
def runs(model: Model, trace: Trace) -> pl.DataFrame:
    return vt.viterbi_paths(model, trace.steps, trace.beliefs)


def test_runs_table_shape_and_order(runs: pl.DataFrame, trace: Trace) -> None:
    assert runs.schema == pl.Schema(vt.RUNS_SCHEMA)
    assert runs.equals(runs.sort("path", "start_step"))
    per_path = runs.group_by("path", maintain_order=True).agg(
        pl.col("end_step").first(),
        pl.col("n_steps").sum(),
        pl.col("end_prob").first(),
        pl.col("join_step").first(),
    )
    assert np.array_equal(per_path["path"].to_numpy(), np.arange(per_path.height))
    # each path is stored from where it leaves the previous one
    assert np.array_equal(
        per_path["n_steps"].to_numpy(),
        per_path["end_step"].to_numpy() - per_path["join_step"].to_numpy(),
    )
    assert per_path["join_step"][0] == -1
    assert per_path["n_steps"].sum() < per_path["end_step"].sum() / 4  # compact
    # end points: every step whose logged mode prob is > 0.6, and the last step
    mode_p = trace.beliefs.group_by("step").agg(pl.col("prob").max()).sort("step")["prob"]
    expected = np.flatnonzero(mode_p.to_numpy().astype(np.float64) > vt.DEFAULT_THRESHOLD)
    expected = np.union1d(expected, [trace.steps.height - 1])
    assert np.array_equal(per_path["end_step"].to_numpy(), expected)
    assert 20 < per_path.height < trace.steps.height  # the trace is neither hopeless nor trivial
    # consecutive runs of one path hold different states (maximal runs)
    same_path = runs["path"].to_numpy()[1:] == runs["path"].to_numpy()[:-1]
    same_state = runs["state"].to_numpy()[1:] == runs["state"].to_numpy()[:-1]
    assert not np.any(same_path & same_state)


def test_paths_feasible_and_log_prob_is_sum_along_path(
    model: Model, trace: Trace, runs: pl.DataFrame
) -> None:
    acts = trace.steps["action"].to_numpy()
    info = runs.group_by("path", maintain_order=True).agg(pl.col("log_prob").first())
    for p in range(0, info.height, 7):
        path = vt.runs_to_states(runs, p)
        for k in range(1, path.size):
            assert model.trans[acts[k]][path[k - 1], path[k]] > 0
        assert info["log_prob"][p] == pytest.approx(path_log_prob(model, trace, path), abs=1e-9)


def test_equals_dense_reference(model: Model, trace: Trace, runs: pl.DataFrame) -> None:
    acts = trace.steps["action"].to_numpy().astype(np.int64)
    obs = trace.steps["observation"].to_numpy().astype(np.int64)
    b0 = trace.beliefs.filter(pl.col("step") == 0)
    tr = vt.trellis(
        model, acts, obs, b0["state"].to_numpy(), b0["prob"].to_numpy(), keep_delta=True
    )
    assert tr.delta is not None
    delta, back = dense_viterbi(model, acts, obs, tr.delta[0])
    np.testing.assert_allclose(tr.delta, delta, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tr.final_delta, tr.delta[-1])
    info = runs.group_by("path", maintain_order=True).agg(pl.col("end_step").first())
    for p, end in enumerate(info["end_step"].to_list()):
        ours = vt.runs_to_states(runs, p)
        assert np.array_equal(ours, dense_backtrack(back, end, int(ours[-1])))


def test_agrees_with_truth_on_most_steps(model: Model) -> None:
    exact, near, mode_exact = [], [], []
    for seed in range(4):
        trace = sample_trace(model, 240, seed)
        runs = vt.viterbi_paths(model, trace.steps, trace.beliefs)
        path = vt.runs_to_states(runs, int(runs["path"].to_numpy().max()))
        truth = trace.states
        metres = np.abs(model.cell_xy[path // 4] - model.cell_xy[truth // 4]).sum(axis=1)
        exact.append(path == truth)
        near.append((metres <= 1) & (path % 4 == truth % 4))
        mode_exact.append(vt.belief_modes(trace.beliefs, 240, model.n_states)[0] == truth)
    # Dead reckoning (advance 0/1/2 cells) leaves the position along a uniform corridor ambiguous
    # by a cell: exact agreement is modest, agreement within 1 m with the right heading is high,
    # and the path (which sees the whole trace) beats the filter's running mode.
    assert np.mean(exact) > 0.55
    assert np.mean(near) > 0.85  # 0.87 on the two-row lobby world (0.9+ on the earlier one)
    assert np.mean(exact) > np.mean(mode_exact)


def test_early_end_equals_trellis_up_to_that_step(model: Model, trace: Trace) -> None:
    acts = trace.steps["action"].to_numpy()
    obs = trace.steps["observation"].to_numpy()
    b0 = trace.beliefs.filter(pl.col("step") == 0)
    s0, p0 = b0["state"].to_numpy(), b0["prob"].to_numpy()
    full = vt.trellis(model, acts, obs, s0, p0)
    for end in (0, 1, 37, 120):
        short = vt.trellis(model, acts[: end + 1], obs[: end + 1], s0, p0)
        state = int(np.argmax(short.final_delta))
        assert np.array_equal(vt.backtrack(full, end, state), vt.backtrack(short, end, state))
        assert np.array_equal(full.backptr[: end + 1], short.backptr)


def test_probe_delta_is_delta_at_end_state(model: Model, trace: Trace) -> None:
    acts = trace.steps["action"].to_numpy()
    obs = trace.steps["observation"].to_numpy()
    b0 = trace.beliefs.filter(pl.col("step") == 0)
    probes = np.full(acts.size, -1)
    probes[[0, 50, acts.size - 1]] = [3, 17, 400]
    tr = vt.trellis(
        model,
        acts,
        obs,
        b0["state"].to_numpy(),
        b0["prob"].to_numpy(),
        probe_states=probes,
        keep_delta=True,
    )
    assert tr.delta is not None
    assert tr.probe_delta[50] == tr.delta[50, 17]
    assert tr.probe_delta[-1] == tr.final_delta[400]
    assert np.isnan(tr.probe_delta[1])


def test_runs_round_trip(model: Model, trace: Trace, runs: pl.DataFrame) -> None:
    acts = trace.steps["action"].to_numpy()
    obs = trace.steps["observation"].to_numpy()
    b0 = trace.beliefs.filter(pl.col("step") == 0)
    tr = vt.trellis(model, acts, obs, b0["state"].to_numpy(), b0["prob"].to_numpy())
    info = runs.group_by("path", maintain_order=True).agg(
        pl.col("end_step").first(), pl.col("state").last()
    )
    ends = info["end_step"].to_numpy()
    flat = vt.backtrack_many(tr, ends, info["state"].to_numpy())
    pieces = np.split(flat, np.cumsum(ends + 1)[:-1])
    for p, piece in enumerate(pieces):
        assert np.array_equal(vt.runs_to_states(runs, p), piece)
        assert np.array_equal(piece, vt.backtrack(tr, int(ends[p]), int(piece[-1])))
    assert all(
        np.array_equal(a, b) for a, b in zip(vt.runs_to_all_states(runs), pieces, strict=True)
    )
    rebuilt = vt.runs_from_paths(flat, ends)
    # any order, repeats: each path is the same as its own back-track
    odd_ends, odd_states = np.array([120, 10, 120, 239, 0]), np.array([44, 3, 45, 44, 9])
    odd = np.split(vt.backtrack_many(tr, odd_ends, odd_states), np.cumsum(odd_ends + 1)[:-1])
    for e, s, piece in zip(odd_ends, odd_states, odd, strict=True):
        assert np.array_equal(piece, vt.backtrack(tr, int(e), int(s)))
    assert not np.array_equal(rebuilt[3], runs["state"].to_numpy())  # the table is compact:
    compact = vt.runs_from_paths(flat, ends, first=vt.join_steps(flat, ends) + 1)
    assert np.array_equal(compact[3], runs["state"].to_numpy())


def test_deterministic(model: Model, trace: Trace, runs: pl.DataFrame) -> None:
    again = vt.viterbi_paths(model, trace.steps, trace.beliefs)
    a, b = io.BytesIO(), io.BytesIO()
    runs.write_parquet(a)
    again.write_parquet(b)
    assert a.getvalue() == b.getvalue()


def test_threshold_changes_end_points(model: Model, trace: Trace) -> None:
    strict = vt.viterbi_paths(model, trace.steps, trace.beliefs, threshold=0.95)
    loose = vt.viterbi_paths(model, trace.steps, trace.beliefs, threshold=0.3)
    assert set(strict["end_step"].unique()) < set(loose["end_step"].unique())
    assert strict["end_step"].max() == loose["end_step"].max() == trace.steps.height - 1


def test_end_steps() -> None:
    mp = np.array([0.9, 0.6, 0.61, 0.1, 0.2])
    assert vt.end_steps(mp, 0.6).tolist() == [0, 2, 4]
    assert vt.end_steps(np.array([0.1]), 0.6).tolist() == [0]
    assert vt.end_steps(np.array([]), 0.6).size == 0


def test_truth_missing_from_b0_is_not_impossible(model: Model) -> None:
    tr = vt.trellis(
        model,
        np.array([STOP, FORWARD, FORWARD]),
        np.array([0, 0, 0]),
        np.array([5]),
        np.array([1.0]),
    )
    assert np.all(np.isfinite(tr.final_delta))
    assert tr.final_delta.max() == pytest.approx(
        tr.final_delta[vt.backtrack(tr, 2, int(np.argmax(tr.final_delta)))[-1]]
    )


def test_predecessors_transpose_trans(model: Model) -> None:
    pred = vt.predecessors(model)
    assert vt.predecessors(model) is pred
    for a in range(4):
        t = model.trans[a].toarray()
        rows = pred.ptr[a]
        for s in (0, 101, model.n_states - 1):
            src = pred.src[rows[s] : rows[s + 1]]
            assert np.array_equal(src, np.flatnonzero(t[:, s]))
            np.testing.assert_allclose(np.exp(pred.logp[rows[s] : rows[s + 1]]), t[src, s])
        assert pred.n_edges[a] == model.trans[a].nnz


def perturbed(model: Model, seed: int) -> Model:
    """The model with random forward-transition and observation probabilities (same sparsity).

    Uniform corridors make exact Viterbi ties (advance 0 then 2 vs 2 then 0 through cells that
    look alike); random probabilities make ties improbable so that paths can be compared exactly.
    """
    rng = np.random.default_rng(seed)
    fwd = model.trans[FORWARD].tocsr(copy=True)
    fwd.data = rng.random(fwd.nnz) + 0.05
    fwd = sp.diags(1.0 / np.asarray(fwd.sum(axis=1)).ravel()) @ fwd
    lik = rng.random(model.obs_lik.shape) + 0.05
    lik /= lik.sum(axis=1, keepdims=True)
    trans = (sp.csr_matrix(fwd), *model.trans[1:])
    return replace(model, trans=trans, obs_lik=lik, hash=f"{model.hash}-perturbed{seed}")


def forward_stretch(model: Model, n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Sampled observations (T,) of forward moves from A0 heading east, and a random prior (S,)."""
    rng = np.random.default_rng(seed)
    trans = model.trans[FORWARD].tocsr()
    s = 4 * model.node_cell["A0"]
    obs = [int(rng.choice(N_OBS, p=model.obs_lik[s]))]
    for _ in range(1, n_steps):
        lo, hi = trans.indptr[s], trans.indptr[s + 1]
        s = int(rng.choice(trans.indices[lo:hi], p=trans.data[lo:hi]))
        obs.append(int(rng.choice(N_OBS, p=model.obs_lik[s])))
    prior = rng.random(model.n_states) + 0.1
    return np.array(obs), prior / prior.sum()


def hmmlearn_viterbi(model: Model, obs: np.ndarray, prior: np.ndarray) -> tuple[float, np.ndarray]:
    hmm = CategoricalHMM(n_components=model.n_states, n_features=N_OBS, init_params="", params="")
    hmm.startprob_ = prior
    hmm.transmat_ = model.trans[FORWARD].toarray()
    hmm.emissionprob_ = model.obs_lik
    logp, states = hmm.decode(obs.reshape(-1, 1), algorithm="viterbi")
    return float(logp), states


def ours_viterbi(model: Model, obs: np.ndarray, prior: np.ndarray) -> tuple[float, np.ndarray]:
    """Our Viterbi on the same input: b_0 is the (dense) posterior of the prior after o_0."""
    b0 = prior * model.obs_lik[:, obs[0]]
    z = float(b0.sum())
    acts = np.full(obs.size, FORWARD)
    acts[0] = STOP
    tr = vt.trellis(model, acts, obs, np.arange(model.n_states), b0 / z)
    path = vt.backtrack(tr, obs.size - 1, int(np.argmax(tr.final_delta)))
    return float(tr.final_delta.max()) + np.log(z), path  # + log z: hmmlearn's joint log-prob


def test_matches_hmmlearn_under_forward(model: Model) -> None:
    """A stretch of forward moves along corridor A into the lobby and corridor B."""
    noisy = perturbed(model, seed=5)
    obs, prior = forward_stretch(noisy, 70, seed=11)
    logp, theirs = hmmlearn_viterbi(noisy, obs, prior)
    ours_logp, ours = ours_viterbi(noisy, obs, prior)
    assert np.array_equal(ours, theirs)
    assert ours_logp == pytest.approx(logp, rel=1e-12)
    # On the real model exact ties exist (see perturbed): the paths may differ, but both are
    # best paths: the same joint log-probability, recomputed along each.
    obs, prior = forward_stretch(model, 70, seed=11)
    logp, theirs = hmmlearn_viterbi(model, obs, prior)
    ours_logp, ours = ours_viterbi(model, obs, prior)
    assert ours_logp == pytest.approx(logp, rel=1e-12)
    for path in (ours, theirs):
        assert joint_log_prob(model, prior, obs, path) == pytest.approx(logp, rel=1e-12)


def joint_log_prob(model: Model, prior: np.ndarray, obs: np.ndarray, path: np.ndarray) -> float:
    """log P(path, obs) under forward moves: log prior + sum of log T + log O."""
    t = model.trans[FORWARD]
    total = float(np.log(prior[path[0]]))
    for k in range(path.size):
        if k:
            total += float(np.log(t[path[k - 1], path[k]]))
        total += float(np.log(model.obs_lik[path[k], obs[k]]))
    return total


def test_bad_input_is_named(model: Model, trace: Trace) -> None:
    gap = trace.steps.filter(pl.col("step") != 5)
    with pytest.raises(SchemaError, match="trace-x: steps must be"):
        vt.viterbi_paths(model, gap, trace.beliefs, origin="trace-x")
    missing = trace.beliefs.filter(pl.col("step") != 9)
    with pytest.raises(SchemaError, match="every step"):
        vt.viterbi_paths(model, trace.steps, missing)
    bad_action = trace.steps.with_columns(pl.lit(7, dtype=pl.Int8).alias("action"))
    with pytest.raises(SchemaError, match="action out of range"):
        vt.viterbi_paths(model, bad_action, trace.beliefs)
    with pytest.raises(SchemaError, match="missing columns"):
        vt.viterbi_paths(model, trace.steps.drop("observation"), trace.beliefs)
    shuffled = trace.beliefs.sort("state")
    with pytest.raises(SchemaError, match="sorted"):
        vt.viterbi_paths(model, trace.steps, shuffled)
    runs = vt.viterbi_paths(model, trace.steps, trace.beliefs)
    with pytest.raises(SchemaError, match="no path 99999"):
        vt.runs_to_states(runs, 99999)
    counts = runs.group_by("path").len().sort("path")
    p = int(counts.filter(pl.col("len") >= 2)["path"][0])  # a path of several runs
    second = runs.filter(pl.col("path") == p)["start_step"][1]
    holed = runs.filter(~((pl.col("path") == p) & (pl.col("start_step") == second)))
    with pytest.raises(SchemaError, match=f"runs of path {p} do not tile"):
        vt.runs_to_states(holed, p)
    with pytest.raises(SchemaError, match="do not tile"):
        vt.runs_to_all_states(holed)
