"""The belief of a bag's steps, logged sparse with the native contract (states >= 1e-4, at
least the top one, renormalised, 6 decimals): a cloud's particle weights summed per Markov state
(nearest cell x nearest heading), else a Gaussian over states from the amcl_pose covariance."""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.core.errors import TraceError
from pipeline.formats.rosbag import BagContents
from pipeline.model.pomdp import Model
from pipeline.model.poses import geometry, state_pose, states_of, wrap

BELIEF_FLOOR = 1e-4  # the logging contract of native traces (simulate.sparse_belief)


def _sparse(step: np.ndarray, state: np.ndarray, w: np.ndarray, n: int, S: int) -> pl.DataFrame:
    """Per-step state weights -> the logged sparse belief (native contract), sorted."""
    key = step.astype(np.int64) * S + state
    uniq, inv = np.unique(key, return_inverse=True)
    wsum = np.bincount(inv, weights=w)
    st, ss = uniq // S, uniq % S
    tot = np.bincount(st, weights=wsum, minlength=n)
    p = wsum / tot[st]
    starts = np.flatnonzero(np.r_[True, np.diff(st) > 0])
    top = np.maximum.reduceat(p, starts)
    group = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, st.size]))
    keep = p >= np.minimum(BELIEF_FLOOR, top[group])
    st, ss, p = st[keep], ss[keep], p[keep]
    p = p / np.bincount(st, weights=p, minlength=n)[st]
    return pl.DataFrame(
        {
            "step": st.astype(np.int32),
            "state": ss.astype(np.int32),
            "prob": np.round(p, 6).astype(np.float32),
        }
    )


def cloud_beliefs(model: Model, contents: BagContents, n: int) -> pl.DataFrame:
    """Particle weights binned into states, per step (the first n clouds)."""
    c = contents.clouds
    assert c is not None
    m = int(c.offsets[n])
    counts = np.diff(c.offsets[: n + 1])
    if (counts == 0).any():
        k = int(np.flatnonzero(counts == 0)[0])
        raise TraceError(contents.label, f"particle cloud {k} has no particles")
    w = c.weight[:m]
    if not np.all(np.isfinite(w)) or (w < 0).any():
        raise TraceError(contents.label, "particle weights must be finite and >= 0")
    step = np.repeat(np.arange(n), counts)
    tot = np.bincount(step, weights=w, minlength=n)
    w = np.where(tot[step] > 0, w, 1.0)  # an all-zero cloud counts its particles evenly
    states = states_of(model, c.x[:m], c.y[:m], c.yaw[:m])
    return _sparse(step, states, w, n, model.n_states)


def gaussian_beliefs(model: Model, contents: BagContents, n: int) -> pl.DataFrame:
    """A Gaussian over states from each amcl_pose's mean and covariance (x, y, yaw)."""
    a = contents.amcl
    assert a is not None
    g = geometry(model)
    steps, states, ws = [], [], []
    for k in range(n):
        mx, my, myaw = a.cols["x"][k], a.cols["y"][k], a.cols["yaw"][k]
        cov = a.cols["cov"][k]
        sxy = np.array([[cov[0], cov[1]], [cov[6], cov[7]]]) + np.eye(2) * 0.01
        syaw = max(float(cov[35]), 1e-3)
        r = 3.0 * float(np.sqrt(np.linalg.eigvalsh(sxy).max())) + 0.75
        cells = np.array(g.tree.query_ball_point([mx, my], r), dtype=np.int64)
        if cells.size == 0:
            _, c0 = g.tree.query([mx, my])
            cells = np.array([int(c0)])
        d = g.cell_xy[cells] - np.array([mx, my])
        md = np.einsum("ij,jk,ik->i", d, np.linalg.inv(sxy), d)
        nh = np.diff(model.cell_state_ptr)[cells]
        cell_of = np.repeat(np.arange(cells.size), nh)
        st = model.cell_state_ptr[cells][cell_of] + (
            np.arange(int(nh.sum())) - np.repeat(np.cumsum(nh) - nh, nh)
        )
        _, _, hyaw = state_pose(model, st)
        logp = -0.5 * md[cell_of] - 0.5 * wrap(hyaw - myaw) ** 2 / syaw
        steps.append(np.full(st.size, k))
        states.append(st)
        ws.append(np.exp(logp - logp.max()))
    return _sparse(
        np.concatenate(steps), np.concatenate(states), np.concatenate(ws), n, model.n_states
    )
