"""Logged beliefs of a simulated run, for the Viterbi tests and benchmark: the navigation
module's Bayes filter over given actions and observations, sparsified as the logger does."""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.model.pomdp import Model
from pipeline.stages import simulate as sim


def steps_frame(actions: list[int] | np.ndarray, obs: list[int] | np.ndarray) -> pl.DataFrame:
    return pl.DataFrame(
        {
            "step": np.arange(len(actions), dtype=np.int32),
            "action": np.asarray(actions, dtype=np.int8),
            "observation": np.asarray(obs, dtype=np.int8),
        }
    )


def filtered_beliefs(
    model: Model, prior: np.ndarray, actions: np.ndarray, obs: np.ndarray
) -> pl.DataFrame:
    """The logged beliefs of a trace: the Bayes filter, sparsified as the logger does."""
    b = prior * model.obs_lik[:, obs[0]]
    b /= b.sum()
    frames = []
    for k in range(actions.size):
        if k:
            b = sim.updated_belief(sim.kinematics(model), model, b, int(actions[k]), int(obs[k]))
        st, p = (np.asarray(x) for x in sim.sparse_belief(b))
        frames.append(
            pl.DataFrame(
                {
                    "step": np.full(st.size, k, dtype=np.int32),
                    "state": st.astype(np.int32),
                    "prob": p.astype(np.float32),
                }
            )
        )
    return pl.concat(frames)
