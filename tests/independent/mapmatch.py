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
from tests.independent.write import TRUTH_DIR

S = 1_000_000_000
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


def poses(bag: Path, topic: str = "/amcl_pose") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, x, y) of a bag's amcl_pose messages."""
    t, x, y = [], [], []
    with AnyReader([bag]) as r:
        cons = [c for c in r.connections if c.topic == topic]
        for con, stamp, raw in r.messages(connections=cons):
            m = r.deserialize(raw, con.msgtype)
            t.append(stamp)
            x.append(m.pose.pose.position.x)
            y.append(m.pose.pose.position.y)
    return np.asarray(t, dtype=np.int64), np.asarray(x), np.asarray(y)


class Matcher:
    """One graph's map and a parameter setting."""

    def __init__(self, graph: graphs.Graph, params: Params, speed_m_s: float) -> None:
        self.graph, self.params, self.speed = graph, params, speed_m_s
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
        common = dict(max_dist=max(2.0, 8 * p.sigma), obs_noise=p.sigma,
                      non_emitting_states=True, max_lattice_width=8)  # fmt: skip
        if p.matcher == "distance":
            return DistanceMatcher(self.map, dist_noise=p.beta, **common)
        return NewsonKrummMatcher(self.map, beta=p.beta, **common)

    def traversals(self, trace: str, t: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[Event]:
        """The matched path of one trace as traversal events (arc = the edge's undirected key)."""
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
        span: list[tuple[float, float] | None] = []
        for k, (r, o) in enumerate(zip(runs, obs, strict=True)):
            if not o:
                span.append(None)
                continue
            length = self.graph.edges[r[0][0]].length_m
            prev_t = next((p[-1][0] for p in reversed(obs[:k]) if p), None)
            next_t = next((p[0][0] for p in obs[k + 1 :] if p), None)
            a = o[0][0] - o[0][1] / v * S
            b = o[-1][0] + (length - o[-1][1]) / v * S
            if prev_t is not None:
                a = max(a, prev_t)
            if next_t is not None:
                b = min(b, next_t)
            span.append((a, b))
        # non-emitting runs share the gap between their timed neighbours by length
        k = 0
        while k < len(runs):
            if span[k] is not None:
                k += 1
                continue
            j = k
            while j < len(runs) and span[j] is None:
                j += 1
            before = span[k - 1][1] if k > 0 and span[k - 1] is not None else None
            after = span[j][0] if j < len(runs) and span[j] is not None else None
            if before is not None and after is not None and after > before:
                lens = np.array([self.graph.edges[runs[i][0][0]].length_m for i in range(k, j)])
                cuts = before + np.concatenate([[0.0], np.cumsum(lens)]) / lens.sum() * (after - before)
                for i in range(k, j):
                    span[i] = (float(cuts[i - k]), float(cuts[i - k + 1]))
            k = j
        # one path: where two consecutive traversals overlap, they meet halfway
        timed = [k for k, sp in enumerate(span) if sp is not None]
        for i, j in itertools.pairwise(timed):
            a, b = span[i], span[j]
            if a is not None and b is not None and a[1] > b[0]:
                mid = (max(a[0], b[0]) + min(a[1], b[1])) / 2
                span[i], span[j] = (a[0], mid), (mid, b[1])
        out = []
        for r, sp in zip(runs, span, strict=True):
            if sp is None or sp[1] <= sp[0]:
                continue
            e = self.graph.edges[r[0][0]]
            w = (sp[1] - sp[0]) / S * v / e.length_m
            out.append(Event(trace, self.key[e.id], int(sp[0]), int(sp[1]), w, e.length_m))
        return out


def run_dataset(folder: Path, params: Params, bags: int | None = None) -> tuple[list[Event], dict[int, list[int]]]:
    """The matcher's events on a writer dataset's bags (the first ``bags``), and the edge -> key map."""
    settings = json.loads((folder / TRUTH_DIR / "writer.json").read_text())
    g = graphs.load(folder / "graph.geojson")
    mm = Matcher(g, params, float(settings["speed_m_s"]))
    events: list[Event] = []
    for bag in sorted((folder / "raw").iterdir())[:bags]:
        t, x, y = poses(bag)
        events += mm.traversals(bag.name, t, x, y)
    return events, {e: [k] for e, k in mm.key.items()}


def evaluate(folder: Path, params: Params, bags: int | None = None) -> dict[str, Any]:
    events, edge_arcs = run_dataset(folder, params, bags)
    names = {b.name for b in sorted((folder / "raw").iterdir())[:bags]}
    truth = [t for t in load_truth(folder) if t.trace in names]
    return {**score(truth, events, edge_arcs), "params": params.__dict__}


def tune(train: Path, bags: int = 5) -> tuple[Params, list[dict[str, Any]]]:
    """The grid's best setting on the training bags: highest F1, then lowest median weight error."""
    tried = []
    for matcher, sigma, beta in itertools.product(GRID["matcher"], GRID["sigma"], GRID["beta"]):
        p = Params(matcher, sigma, beta)
        fig = evaluate(train, p, bags)
        tried.append(fig)
    best = max(tried, key=lambda f: (round(f["f1"], 4), -f["weight_error_median"]))
    return Params(**best["params"]), tried


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.independent.mapmatch", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--truth", type=Path, required=True, help="a writer dataset (its --out)")
    ap.add_argument("--train", type=Path, default=None, help="a writer dataset to tune on")
    ap.add_argument("--train-bags", type=int, default=5)
    ap.add_argument("--bags", type=int, default=None, help="score only the first N bags")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    logging.getLogger("be.kuleuven.cs.dtai.mapmatching").setLevel(logging.ERROR)
    params = Params()
    if a.train is not None:
        t0 = time.monotonic()
        params, tried = tune(a.train, a.train_bags)
        print(f"tuned on {a.train_bags} bags of {a.train} in {time.monotonic() - t0:.0f} s: {params}")
    fig = evaluate(a.truth, params, a.bags)
    print(render(fig))
    if a.json:
        a.json.write_text(json.dumps(fig, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
