"""A peer to beat: HMM map matching (Newson & Krumm 2009, as leuvenmapmatching implements it)
of a bag's /amcl_pose onto the route graph, its matched edges turned into traversals.

Emissions by the distance of a pose to an edge (``sigma``, m), transitions by how far the
route distance between two matched points differs from the distance between the poses
(``beta``, m), non-emitting states for edges crossed between two poses. A run of matches on one
edge is a traversal: it enters when the first matched point, walked back at the nominal speed
to the edge's start, left it (never before the previous pose), and exits likewise forward to
the edge's end (never after the next pose); an edge crossed between two poses only (non-emitting)
shares the time between its neighbours by length. Weight = time x nominal speed / length.

    python -m tests.independent.mapmatch --truth DIR [--train DIR] [--bags N] [--json FILE]

scores the matcher on DIR's bags with the scorer's rule; with --train, the parameters are the
best of a small grid on the training bags (a different seed: never the bags scored).
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from leuvenmapmatching.map.inmem import InMemMap
from leuvenmapmatching.matcher.distance import DistanceMatcher
from leuvenmapmatching.matcher.newsonkrumm import NewsonKrummMatcher
from rosbags.highlevel import AnyReader

from tests.independent import graphs
from tests.independent.score import Event, load_truth, render, score

S = 1_000_000_000
# leuvenmapmatching warns once per match that it searches without an R-tree (the graphs are small)
logging.getLogger("be.kuleuven.cs.dtai.mapmatching").setLevel(logging.ERROR)
GRID: dict[str, list[Any]] = {
    "matcher": ["newsonkrumm", "distance"],
    "sigma": [0.1, 0.25, 0.5],
    "beta": [0.5, 2.0],
}


@dataclass(frozen=True)
class Params:
    matcher: str = "newsonkrumm"
    sigma: float = 0.25  # emission sd, m
    beta: float = 2.0  # transition scale, m


def poses(
    bag: Path, topic: str = "/amcl_pose", cmd: str = "/cmd_vel"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(t_ns, x, y) of a bag's amcl_pose messages, and its nominal speed: the median commanded
    speed while moving (m/s; 0.5 without /cmd_vel)."""
    t, x, y, v = [], [], [], []
    with AnyReader([bag]) as r:
        cons = [c for c in r.connections if c.topic in (topic, cmd)]
        for con, stamp, raw in r.messages(connections=cons):
            m: Any = r.deserialize(raw, con.msgtype)
            if con.topic == cmd:
                lin = m.twist.linear.x if hasattr(m, "twist") else m.linear.x
                if abs(lin) > 1e-3:
                    v.append(abs(lin))
                continue
            t.append(stamp)
            x.append(m.pose.pose.position.x)
            y.append(m.pose.pose.position.y)
    speed = float(np.median(v)) if v else 0.5
    return np.asarray(t, dtype=np.int64), np.asarray(x), np.asarray(y), speed


class Matcher:
    """One graph's map and a parameter setting."""

    def __init__(self, graph: graphs.Graph, params: Params) -> None:
        self.graph, self.params, self.speed = graph, params, 0.5
        self.map = InMemMap(graph.name, use_latlon=False, use_rtree=False, index_edges=True)
        for n, (x, y) in graph.nodes.items():
            self.map.add_node(n, (y, x))
        self.edge_of: dict[tuple[int, int], int] = {}
        for e in sorted(graph.edges.values(), key=lambda e: e.id):
            if (e.start, e.end) not in self.edge_of:
                self.edge_of[(e.start, e.end)] = e.id
                self.map.add_edge(e.start, e.end)
        self.key: dict[int, int] = {}  # edge -> its undirected key (the lower id of the pair)
        for e in graph.edges.values():
            rev = graph.reverse_of(e)
            self.key[e.id] = min(e.id, rev.id) if rev else e.id

    def _matcher(self) -> Any:
        p = self.params
        common = dict(
            max_dist=max(2.0, 8 * p.sigma),
            obs_noise=p.sigma,
            non_emitting_states=True,
            max_lattice_width=8,
        )
        if p.matcher == "distance":
            return DistanceMatcher(self.map, dist_noise=p.beta, **common)
        return NewsonKrummMatcher(self.map, beta=p.beta, **common)

    def traversals(
        self, trace: str, t: np.ndarray, x: np.ndarray, y: np.ndarray, speed_m_s: float
    ) -> list[Event]:
        """The matched path of one trace as traversal events (arc = the edge's undirected key),
        timed and weighted at the trace's nominal speed."""
        self.speed = speed_m_s
        if t.size < 2:
            return []
        m = self._matcher()
        m.match([(float(b), float(a)) for a, b in zip(x, y, strict=True)])
        # per match: (edge id, time or None for a non-emitting state, metres along the edge)
        seq: list[tuple[int, int | None, float]] = []
        for bm in m.lattice_best:
            em = bm.edge_m
            eid = self.edge_of.get((em.l1, em.l2))
            if eid is None:
                continue
            along = float(np.clip(em.ti, 0.0, 1.0)) * self.graph.edges[eid].length_m
            emit = bm.obs_ne == 0
            seq.append((eid, int(t[bm.obs]) if emit else None, along))
        runs: list[list[tuple[int, int | None, float]]] = []
        for item in seq:
            if runs and runs[-1][0][0] == item[0]:
                runs[-1].append(item)
            else:
                runs.append([item])
        return self._timed(trace, runs)

    def _timed(self, trace: str, runs: list[list[tuple[int, int | None, float]]]) -> list[Event]:
        v = self.speed
        obs = [[(tt, d) for _, tt, d in r if tt is not None] for r in runs]
        lo = np.full(len(runs), np.nan)  # entry, ns (NaN: not timed yet)
        hi = np.full(len(runs), np.nan)
        for k, (r, o) in enumerate(zip(runs, obs, strict=True)):
            if not o:
                continue
            length = self.graph.edges[r[0][0]].length_m
            prev_t = next((p[-1][0] for p in reversed(obs[:k]) if p), None)
            next_t = next((p[0][0] for p in obs[k + 1 :] if p), None)
            lo[k] = o[0][0] - o[0][1] / v * S
            hi[k] = o[-1][0] + (length - o[-1][1]) / v * S
            if prev_t is not None:
                lo[k] = max(lo[k], prev_t)
            if next_t is not None:
                hi[k] = min(hi[k], next_t)
        # non-emitting runs share the gap between their timed neighbours by length
        k = 0
        while k < len(runs):
            if not np.isnan(lo[k]):
                k += 1
                continue
            j = k
            while j < len(runs) and np.isnan(lo[j]):
                j += 1
            if k > 0 and j < len(runs) and lo[j] > hi[k - 1]:
                lens = np.array([self.graph.edges[runs[i][0][0]].length_m for i in range(k, j)])
                cuts = np.concatenate([[0.0], np.cumsum(lens)]) / lens.sum()
                cuts = hi[k - 1] + cuts * (lo[j] - hi[k - 1])
                lo[k:j], hi[k:j] = cuts[:-1], cuts[1:]
            k = j
        # one path: where two consecutive traversals overlap, they meet halfway
        timed = np.flatnonzero(~np.isnan(lo)).tolist()
        for i, j in itertools.pairwise(timed):
            if hi[i] > lo[j]:
                mid = (max(lo[i], lo[j]) + min(hi[i], hi[j])) / 2
                hi[i] = lo[j] = mid
        out = []
        for k, r in enumerate(runs):
            if np.isnan(lo[k]) or hi[k] <= lo[k]:
                continue
            e = self.graph.edges[r[0][0]]
            w = (hi[k] - lo[k]) / S * v / e.length_m
            out.append(Event(trace, self.key[e.id], int(lo[k]), int(hi[k]), float(w), e.length_m))
        return out


def run_dataset(
    folder: Path, params: Params, bags: int | None = None
) -> tuple[list[Event], dict[int, list[int]]]:
    """The matcher's events on the first ``bags`` bags of DIR/raw on DIR/graph.geojson, and the
    nav2 edge -> key map for the scorer."""
    mm = Matcher(graphs.load(folder / "graph.geojson"), params)
    events: list[Event] = []
    for bag in sorted((folder / "raw").iterdir())[:bags]:
        t, x, y, speed = poses(bag)
        events += mm.traversals(bag.name, t, x, y, speed)
    return events, {e: [k] for e, k in mm.key.items()}


def evaluate(folder: Path, params: Params, bags: int | None = None) -> dict[str, Any]:
    """The matcher's figures on DIR's first ``bags`` bags against DIR's truth."""
    events, edge_arcs = run_dataset(folder, params, bags)
    names = {b.name for b in sorted((folder / "raw").iterdir())[:bags]}
    truth = [t for t in load_truth(folder) if t.trace in names]
    return {**score(truth, events, edge_arcs), "params": params.__dict__}


def _evaluate(args: tuple[Path, Params, int]) -> dict[str, Any]:
    return evaluate(*args)


def tune(train: Path, bags: int = 5, jobs: int = 1) -> tuple[Params, list[dict[str, Any]]]:
    """The grid's best setting on the training bags: highest F1, then lowest median weight error."""
    grid = [Params(m, s, b) for m, s, b in itertools.product(*GRID.values())]
    work = [(train, p, bags) for p in grid]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            tried = list(pool.map(_evaluate, work))
    else:
        tried = [_evaluate(w) for w in work]
    best = max(tried, key=lambda f: (round(f["f1"], 4), -f["weight_error_median"]))
    return Params(**best["params"]), tried


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tests.independent.mapmatch",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--truth", type=Path, required=True, help="a writer dataset (its --out)")
    ap.add_argument("--train", type=Path, default=None, help="a writer dataset to tune on")
    ap.add_argument("--train-bags", type=int, default=5)
    ap.add_argument("--bags", type=int, default=None, help="score only the first N bags")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    params = Params()
    if a.train is not None:
        t0 = time.monotonic()
        params, _ = tune(a.train, a.train_bags)
        print(
            f"tuned on {a.train_bags} bags of {a.train} in {time.monotonic() - t0:.0f} s: {params}"
        )
    fig = evaluate(a.truth, params, a.bags)
    print(render(fig))
    if a.json:
        a.json.write_text(json.dumps(fig, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
