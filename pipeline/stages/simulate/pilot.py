"""The navigation module: per-model step arrays, the route vote, the pilot and the belief update."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from pipeline.model.pomdp import (
    FORWARD,
    LEFT,
    RIGHT,
    STOP,
    Model,
    obs_code,
)

OFF_ROUTE_COST = 8.0  # cost per cell step off the route: off-route cells head back to the route
BELIEF_FLOOR = 1e-4  # the logged belief keeps states at least this likely
AROUND = 4  # a vote to turn around: executed as two turn_left steps
COMMIT_MAX = 40  # after turning around, turn-around votes wait for a landmark or this many steps
PLAIN_CORRIDOR = obs_code(0, 1, 0)  # wall left, opening ahead, wall right: no landmark


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Per-model arrays of the step loop, built once per model."""

    trans_t: tuple[sp.csr_matrix, ...]  # per action, trans[a].T as CSR: belief prediction
    cum: tuple[np.ndarray, ...]  # per action, row-wise cumulative transition probabilities
    cells: np.ndarray  # (S,) cell of each state
    headings: np.ndarray  # (S,) heading of each state
    edge_from: np.ndarray  # (E,) cell c of each directed link c -> nbr[c, h]
    edge_heading: np.ndarray  # (E,) heading h of the link
    edge_to: np.ndarray  # (E,) the neighbour cell
    edge_arc: np.ndarray  # (E,) arc id of the link


_KIN: dict[str, Kinematics] = {}


def kinematics(model: Model) -> Kinematics:
    """The step-loop arrays of a model, memoised by model hash."""
    if model.hash not in _KIN:
        cum = []
        for m in model.trans:
            c = np.cumsum(m.data)
            starts = m.indptr[:-1]
            # subtract the running total before each row: cumulative sums restart per row
            offset = np.where(starts > 0, c[np.maximum(starts - 1, 0)], 0.0)
            cum.append(c - np.repeat(offset, np.diff(m.indptr)))
        c_idx, h_idx = np.nonzero(model.nbr >= 0)
        _KIN[model.hash] = Kinematics(
            trans_t=tuple(sp.csr_matrix(m.T) for m in model.trans),
            cum=tuple(cum),
            cells=model.state_cell,
            headings=model.state_heading,
            edge_from=c_idx,
            edge_heading=h_idx,
            edge_to=model.nbr[c_idx, h_idx],
            edge_arc=model.nbr_arc[c_idx, h_idx],
        )
    return _KIN[model.hash]


def desired_headings(model: Model, route: list[int], goal_cell: int) -> np.ndarray:
    """(C,) heading each cell should leave by toward the goal, -1 at the goal or if unreachable.

    Shortest paths to the goal cell with cost 1 per cell step on route arcs and OFF_ROUTE_COST
    elsewhere, so on-route cells follow the route and off-route cells head back to it.
    """
    kin = kinematics(model)
    on_route = np.isin(kin.edge_arc, np.asarray(route, dtype=np.int64))
    w = np.where(on_route, 1.0, OFF_ROUTE_COST)
    n = model.n_cells
    # links are symmetric with equal weights both ways, so distances *from* the goal are
    # distances *to* it
    g = sp.csr_matrix((w, (kin.edge_from, kin.edge_to)), shape=(n, n))
    dist = csgraph.dijkstra(g, directed=True, indices=goal_cell)
    # cost of leaving c by heading h = link weight + distance of the neighbour to the goal
    total = np.full(model.nbr.shape, np.inf)
    total[kin.edge_from, kin.edge_heading] = w + dist[kin.edge_to]
    best: np.ndarray = np.argmin(total, axis=1)
    best[~np.isfinite(total.min(axis=1))] = -1
    best[goal_cell] = -1
    return best


def state_votes(model: Model, desired: np.ndarray, goal_cell: int) -> np.ndarray:
    """(S,) what each state votes for: forward if it faces its cell's desired heading, else the
    turn toward it the shorter way round its cell's headings (AROUND if both ways are as long);
    states in the goal cell (or cut off from it) vote stop."""
    kin = kinematics(model)
    d = desired[kin.cells]
    n_head = np.diff(model.cell_state_ptr)[kin.cells]
    diff = (d - kin.headings) % n_head
    # on a cell of 4 headings diff is 1 left, 2 around, 3 right
    vote: np.ndarray = np.where(
        diff == 0,
        FORWARD,
        np.where(2 * diff < n_head, LEFT, np.where(2 * diff > n_head, RIGHT, AROUND)),
    ).astype(np.int64)
    vote[(d < 0) | (kin.cells == goal_cell)] = STOP
    return vote


@dataclass
class Pilot:
    """The navigation module's action choice: a belief-weighted vote, with a turn-around macro.

    Each state votes with its probability; the choice with the most mass wins (ties: the lower
    code). A turn-around is two turn_left steps; after it, turn-around votes do not count until
    the robot sees a landmark (any observation but a plain corridor's wall-opening-wall) or
    COMMIT_MAX steps pass. Without this commitment a belief split between "before" and "past" a
    junction in a featureless corridor makes the robot shuttle back and forth forever; with it
    the robot keeps going until something tells it where it is.
    """

    pending_left: bool = False
    committed_since: int = -1  # step of the turn-around's second turn, -1 when not committed

    def action(self, k: int, votes_of: np.ndarray, belief: np.ndarray, last_obs: int) -> int:
        """The action of step k (FORWARD, LEFT, RIGHT or STOP) from b_{k-1} and o_{k-1}."""
        if self.pending_left:
            self.pending_left = False
            return LEFT
        if self.committed_since >= 0 and (
            last_obs != PLAIN_CORRIDOR or k - self.committed_since > COMMIT_MAX
        ):
            self.committed_since = -1
        votes = np.bincount(votes_of, weights=belief, minlength=5)
        if self.committed_since >= 0:
            votes[AROUND] = -1.0
        choice = int(np.argmax(votes))
        if choice == AROUND:
            self.pending_left = True
            self.committed_since = k + 1
            return LEFT
        return choice


def updated_belief(
    kin: Kinematics, model: Model, belief: np.ndarray, action: int, obs: int
) -> np.ndarray:
    """Bayes update: normalise(obs_lik[:, o] * trans[a].T @ b); (S,) float64."""
    pred = kin.trans_t[action] @ belief
    post = pred * model.obs_lik[:, obs]
    total = post.sum()
    if total > 0:
        return np.asarray(post / total)
    # an observation the model calls impossible (only with zero sensor noise): keep the prediction
    return np.asarray(pred / pred.sum())


def sparse_belief(belief: np.ndarray) -> tuple[list[int], list[float]]:
    """The logged belief: states with prob >= BELIEF_FLOOR (at least the top one), renormalised,
    rounded to 6 decimals, by state id."""
    floor = min(BELIEF_FLOOR, float(belief.max()))
    idx = np.flatnonzero(belief >= floor)
    p = belief[idx]
    return idx.tolist(), np.round(p / p.sum(), 6).tolist()
