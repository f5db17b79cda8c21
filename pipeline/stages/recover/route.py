"""Evidence the robot already logs: nav2_route's ComputeAndTrackRoute feedback.

Where a bag records the route server's action feedback (``current_edge_id``, ``last_node_id``,
``next_node_id``; the hidden topic ``.../compute_and_track_route/_action/feedback``), each
message says from its log time on which graph edge the robot drives, until the next one. It
serves twice: as the ``route`` evidence mode (decode.py: states off the edge the server tracks
pay ``ROUTE_PENALTY`` nats) and, in every mode, as a check of the recovery from the cloud: the
share of recovered traversals whose arc is one the server's edge at their midpoint maps onto.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from pipeline.model.arcs import ArcModel
from pipeline.model.world import World

FEEDBACK_TYPE = "nav2_msgs/action/ComputeAndTrackRoute_FeedbackMessage"
ROUTE_PENALTY = 6.0  # nats a state pays per update off the edge the route server tracks


@dataclass(frozen=True)
class RouteFeedback:
    """The route server's feedback, in log time order: (n,) each."""

    t_ns: np.ndarray  # int64 log time
    edge: np.ndarray  # int64 current_edge_id (nav2)
    last: np.ndarray  # int64 last_node_id
    next: np.ndarray  # int64 next_node_id

    def __len__(self) -> int:
        return int(self.t_ns.size)


def has_feedback(topics: dict[str, str]) -> bool:
    """Whether a bag's topics (name -> type) hold the route server's feedback."""
    return FEEDBACK_TYPE in topics.values()


def read_feedback(bag: Path) -> RouteFeedback | None:
    """The route feedback of a bag (rosbag2 folder or ROS 2 MCAP), None if it cannot be read."""
    from rosbags.highlevel import AnyReader  # only bags that record the route server

    rows: list[tuple[int, int, int, int]] = []
    try:
        with AnyReader([bag]) as r:
            cons = [c for c in r.connections if c.msgtype == FEEDBACK_TYPE]
            for con, t, raw in r.messages(connections=cons):
                msg: Any = r.deserialize(raw, con.msgtype)
                fb = msg.feedback
                rows.append(
                    (int(t), int(fb.current_edge_id), int(fb.last_node_id), int(fb.next_node_id))
                )
    except Exception:  # a damaged or foreign layout: the evidence is optional, the cloud is not
        return None
    if not rows:
        return None
    a = np.array(sorted(rows), dtype=np.int64)
    return RouteFeedback(a[:, 0], a[:, 1], a[:, 2], a[:, 3])


def edge_arcs(world: World) -> dict[int, set[int]]:
    """nav2 edge id -> the world arcs it maps onto (one, or a chain for a split edge)."""
    out: dict[int, set[int]] = {}
    for a in world.arcs.values():
        for e in (*a.forward, *a.reverse):
            out.setdefault(int(e), set()).add(a.id)
    return out


def step_mask(
    am: ArcModel, world: World, fb: RouteFeedback, t_step: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per update the directed arcs on the edge the server tracks then, as a CSR (ptr (K+1,),
    directed arc ids); an update before the first feedback, or after the last node of a
    route, lists none (no evidence)."""
    by_edge = edge_arcs(world)
    directed: dict[int, np.ndarray] = {}
    i = np.searchsorted(fb.t_ns, t_step, side="right") - 1
    out: list[np.ndarray] = []
    for j in i.tolist():
        if j < 0 or fb.last[j] == fb.next[j] or int(fb.edge[j]) not in by_edge:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        e = int(fb.edge[j])
        if e not in directed:
            directed[e] = np.flatnonzero(np.isin(am.arc_ids, list(by_edge[e])))
        out.append(directed[e])
    ptr = np.r_[0, np.cumsum([a.size for a in out])].astype(np.int64)
    return ptr, (np.concatenate(out) if out else np.zeros(0)).astype(np.int64)


def agreement(events: pl.DataFrame, world: World, fb: RouteFeedback | None) -> float:
    """Share of the traversals (with feedback before their midpoint) whose arc the server's
    current edge at that instant maps onto; NaN without feedback."""
    if fb is None or not len(fb):
        return float("nan")
    by_edge = edge_arcs(world)
    tr = events.filter(pl.col("kind") == "traversal")
    mid = (tr["entry_ns"].to_numpy() // 2 + tr["exit_ns"].to_numpy() // 2).astype(np.int64)
    i = np.searchsorted(fb.t_ns, mid, side="right") - 1
    seen = agree = 0
    for arc, j in zip(tr["arc"].to_list(), i.tolist(), strict=True):
        if j < 0:
            continue
        seen += 1
        agree += int(arc in by_edge.get(int(fb.edge[j]), set()))
    return agree / seen if seen else float("nan")
