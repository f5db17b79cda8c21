"""A run's topics as Nav2 with AMCL and nav2_route publish them, serialized by rosbags.

/odom (nav_msgs/Odometry), /tf (odom -> base_link at the odometry rate; map -> odom at each
localiser update), /cmd_vel (Twist) at the odometry rate; /particle_cloud
(nav2_msgs/ParticleCloud) and /amcl_pose (PoseWithCovarianceStamped) at each update;
/goal_pose (PoseStamped) per leg; with route topics, nav2_route's ComputeAndTrackRoute feedback
(at each leg's start and each node reached) and its /route (nav2_msgs/Route) per leg.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from tests.independent import bagio
from tests.independent.amcl import Clouds, Odometry
from tests.independent.bagio import Slot, Template, Topic, header, pose, pose_values, stamp_values
from tests.independent.graphs import Graph
from tests.independent.robot import Run, Samples

FEEDBACK_TOPIC = "/compute_and_track_route/_action/feedback"
ROUTE_TOPIC = "/route"
BASE = "base_link"


def _vec3(ts: Typestore, x: Any = 0.0, y: Any = 0.0, z: Any = 0.0) -> Any:
    return ts.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _cov(ts: Typestore, slot: Slot, p: str, terms: tuple[int, ...]) -> np.ndarray:
    cov = np.zeros(36, dtype=np.float64)
    for i in terms:
        cov[i] = slot(f"{p}c{i}", "f8")
    return cov


class Templates:
    """The fixed layouts of the high-rate topics, for one typestore and particle count."""

    def __init__(self, ts: Typestore, particles: int) -> None:
        T = ts.types
        self.ts = ts

        def odom(slot: Slot) -> Any:
            return T["nav_msgs/msg/Odometry"](
                header=header(ts, slot, "", "odom"),
                child_frame_id=BASE,
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose(ts, slot, "p"), covariance=_cov(ts, slot, "p", (0, 7, 35))
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=_vec3(ts, x=slot("v", "f8")), angular=_vec3(ts, z=slot("w", "f8"))
                    ),
                    covariance=_cov(ts, slot, "t", (0, 35)),
                ),
            )

        def tf(parent: str, child: str) -> Any:
            def make(slot: Slot) -> Any:
                tr = T["geometry_msgs/msg/TransformStamped"](
                    header=header(ts, slot, "", parent),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=_vec3(ts, x=slot("px", "f8"), y=slot("py", "f8")),
                        rotation=T["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=slot("pqz", "f8"), w=slot("pqw", "f8")
                        ),
                    ),
                )
                return T["tf2_msgs/msg/TFMessage"](transforms=[tr])

            return make

        def twist(slot: Slot) -> Any:
            return T["geometry_msgs/msg/Twist"](
                linear=_vec3(ts, x=slot("v", "f8")), angular=_vec3(ts, z=slot("w", "f8"))
            )

        def cloud(slot: Slot) -> Any:
            parts = [
                T["nav2_msgs/msg/Particle"](
                    pose=pose(ts, slot, f"{i}_"), weight=slot(f"{i}_w", "f8")
                )
                for i in range(particles)
            ]
            return T["nav2_msgs/msg/ParticleCloud"](
                header=header(ts, slot, "", "map"), particles=parts
            )

        def amcl(slot: Slot) -> Any:
            return T["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=header(ts, slot, "", "map"),
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose(ts, slot, "p"), covariance=_cov(ts, slot, "p", (0, 1, 6, 7, 35))
                ),
            )

        self.odom = Template(ts, "nav_msgs/msg/Odometry", odom)
        self.tf_odom = Template(ts, "tf2_msgs/msg/TFMessage", tf("odom", BASE))
        self.tf_map = Template(ts, "tf2_msgs/msg/TFMessage", tf("map", "odom"))
        self.cmd = Template(ts, "geometry_msgs/msg/Twist", twist)
        self.cloud = Template(ts, "nav2_msgs/msg/ParticleCloud", cloud)
        self.amcl = Template(ts, "geometry_msgs/msg/PoseWithCovarianceStamped", amcl)


def _rows(tpl: Template, values: dict[str, np.ndarray]) -> np.ndarray:
    rows = tpl.rows(values)
    n = rows.shape[0]
    tpl.check(values, rows, sorted({0, n // 2, n - 1}))
    return rows


def topics(
    tp: Templates, graph: Graph, run: Run, s: Samples, od: Odometry, cl: Clouds, route_topics: bool
) -> list[Topic]:
    """All topics of one run."""
    n = s.t.size
    st = stamp_values(s.t)
    odom_v = {
        **st,
        **pose_values(od.x, od.y, od.yaw, "p"),
        "v": od.v,
        "w": od.w,
        "pc0": np.full(n, 1e-3),
        "pc7": np.full(n, 1e-3),
        "pc35": np.full(n, 1e-3),
        "tc0": np.full(n, 1e-4),
        "tc35": np.full(n, 1e-4),
    }
    tf_odom = _rows(tp.tf_odom, {**st, **pose_values(od.x, od.y, od.yaw, "p")})
    # map -> odom = estimate o odom^-1 at each update
    i = cl.idx
    mo_yaw = cl.eyaw - od.yaw[i]
    c, sn = np.cos(mo_yaw), np.sin(mo_yaw)
    mo_x = cl.ex - (c * od.x[i] - sn * od.y[i])
    mo_y = cl.ey - (sn * od.x[i] + c * od.y[i])
    tu = s.t[i]
    stu = stamp_values(tu)
    tf_map = _rows(tp.tf_map, {**stu, **pose_values(mo_x, mo_y, mo_yaw, "p")})
    tf_t = np.concatenate([s.t, tu])
    tf_rows = [r.tobytes() for r in tf_odom] + [r.tobytes() for r in tf_map]
    cloud_v: dict[str, np.ndarray] = dict(stu)
    for j in range(cl.px.shape[1]):
        cloud_v.update(pose_values(cl.px[:, j], cl.py[:, j], cl.pyaw[:, j], f"{j}_"))
        cloud_v[f"{j}_w"] = cl.pw[:, j]
    amcl_v = {
        **stu,
        **pose_values(cl.ex, cl.ey, cl.eyaw, "p"),
        "pc0": cl.cov_xx,
        "pc1": cl.cov_xy,
        "pc6": cl.cov_xy,
        "pc7": cl.cov_yy,
        "pc35": cl.cov_aa,
    }
    out = [
        Topic("/odom", "nav_msgs/msg/Odometry", s.t, _rows(tp.odom, odom_v)),
        Topic("/tf", "tf2_msgs/msg/TFMessage", tf_t, tf_rows),
        Topic("/cmd_vel", "geometry_msgs/msg/Twist", s.t, _rows(tp.cmd, {"v": s.v, "w": s.w})),
        Topic("/particle_cloud", "nav2_msgs/msg/ParticleCloud", tu, _rows(tp.cloud, cloud_v)),
        Topic(
            "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", tu, _rows(tp.amcl, amcl_v)
        ),
        _goals(tp.ts, graph, run),
    ]
    if route_topics:
        out += _route_topics(tp.ts, graph, run)
    return out


def _header(ts: Typestore, t_ns: int, frame: str) -> Any:
    T = ts.types
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // bagio.S, nanosec=t_ns % bagio.S),
        frame_id=frame,
    )


def _pose(ts: Typestore, x: float, y: float, yaw: float) -> Any:
    T = ts.types
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
        ),
    )


def _goals(ts: Typestore, graph: Graph, run: Run) -> Topic:
    T = ts.types
    rows, stamps = [], []
    for leg in run.legs:
        x, y = graph.nodes[leg["goal"]]
        yaw = graph.edges[leg["edges"][-1]].heading
        msg = T["geometry_msgs/msg/PoseStamped"](
            header=_header(ts, leg["t_ns"], "map"), pose=_pose(ts, x, y, yaw)
        )
        rows.append(bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")))
        stamps.append(leg["t_ns"])
    return Topic("/goal_pose", "geometry_msgs/msg/PoseStamped", np.asarray(stamps), rows)


def _route_msg(ts: Typestore, graph: Graph, t_ns: int, edges: list[int]) -> Any:
    T = ts.types
    nodes = [graph.edges[edges[0]].start] + [graph.edges[e].end for e in edges]
    return T["nav2_msgs/msg/Route"](
        header=_header(ts, t_ns, "map"),
        route_cost=float(sum(graph.edges[e].length_m for e in edges)),
        nodes=[
            T["nav2_msgs/msg/RouteNode"](
                nodeid=n,
                position=T["geometry_msgs/msg/Point"](
                    x=graph.nodes[n][0], y=graph.nodes[n][1], z=0.0
                ),
            )
            for n in nodes
        ],
        edge_ids=np.asarray(edges, dtype=np.uint16),
    )


def _route_topics(ts: Typestore, graph: Graph, run: Run) -> list[Topic]:
    """nav2_route's feedback (last node reached, next node, current edge) at each leg's start
    and at each node the robot reaches, and the route of each leg."""
    T = ts.types
    fb_type = "nav2_msgs/action/ComputeAndTrackRoute_FeedbackMessage"
    fb_rows, fb_t, rt_rows, rt_t = [], [], [], []
    by_leg: dict[int, list[dict[str, Any]]] = {}
    for tr in run.traversals:
        at = max(k for k, lg in enumerate(run.legs) if lg["t_ns"] <= tr["entry_ns"])
        by_leg.setdefault(at, []).append(tr)
    for k, leg in enumerate(run.legs):
        route = _route_msg(ts, graph, leg["t_ns"], leg["edges"])
        rt_rows.append(bytes(ts.serialize_cdr(route, "nav2_msgs/msg/Route")))
        rt_t.append(leg["t_ns"])
        uuid = T["unique_identifier_msgs/msg/UUID"](
            uuid=np.frombuffer(k.to_bytes(16, "little"), dtype=np.uint8).copy()
        )
        trs = by_leg.get(k, [])
        # (time, last node, next node, current edge): at the start, then at each node reached
        events = [(leg["t_ns"], trs[0]["start_node"], trs[0]["end_node"], trs[0]["edge"])]
        for a, b in zip(trs, [*trs[1:], None], strict=True):
            if b is None:
                events.append((a["exit_ns"], a["end_node"], a["end_node"], a["edge"]))
            else:
                events.append((a["exit_ns"], a["end_node"], b["end_node"], b["edge"]))
        for t, last, nxt, edge in events:
            fb = T["nav2_msgs/action/ComputeAndTrackRoute_Feedback"](
                last_node_id=last,
                next_node_id=nxt,
                current_edge_id=edge,
                route=route,
                path=T["nav_msgs/msg/Path"](header=_header(ts, t, "map"), poses=[]),
                operations_triggered=[],
                rerouted=False,
            )
            msg = T[fb_type](goal_id=uuid, feedback=fb)
            fb_rows.append(bytes(ts.serialize_cdr(msg, fb_type)))
            fb_t.append(t)
    return [
        Topic(FEEDBACK_TOPIC, fb_type, np.asarray(fb_t), fb_rows),
        Topic(ROUTE_TOPIC, "nav2_msgs/msg/Route", np.asarray(rt_t), rt_rows),
    ]
