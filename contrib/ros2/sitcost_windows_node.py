"""A ROS 2 node that keeps a Navigation2 route server on sitcost's learned costs.

It sends the current window's nav2_msgs/srv/DynamicEdges request (from ``sitcost nav2 windows``)
when it starts and again at each window's start, then asks the route server to reroute a
tracked route. Time is the node's clock (``use_sim_time`` honoured); which window holds it is
sitcost_schedule.Schedule's answer (the site's time zone, windows reused by local weeks).

    ros2 run --prefix 'python3' ... or: python3 sitcost_windows_node.py --ros-args \
        -p windows:=/path/to/windows.json -p use_sim_time:=false

Parameters: ``windows`` (path), ``service`` (default: the file's), ``reroute_service``
(``/route_server/ReroutingService/reroute``; empty: do not reroute), ``period_s`` (1.0: how
often the clock is read; a window change is sent within that).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import rclpy
from nav2_msgs.msg import EdgeCost
from nav2_msgs.srv import DynamicEdges
from rclpy.node import Node
from std_srvs.srv import Trigger

sys.path.insert(0, str(Path(__file__).parent))
from sitcost_schedule import Schedule


def to_msg(request: dict[str, Any]) -> DynamicEdges.Request:
    """The windows.json request as the service's request message."""
    msg = DynamicEdges.Request()
    msg.closed_edges = [int(e) for e in request["closed_edges"]]
    msg.opened_edges = [int(e) for e in request["opened_edges"]]
    msg.adjust_edges = [
        EdgeCost(edgeid=int(a["edgeid"]), cost=float(a["cost"])) for a in request["adjust_edges"]
    ]
    return msg


class WindowsSender(Node):
    def __init__(self) -> None:
        super().__init__("sitcost_windows")
        path = self.declare_parameter("windows", "").value
        self.schedule = Schedule.load(path)
        service = self.declare_parameter("service", self.schedule.service).value
        reroute = self.declare_parameter(
            "reroute_service", "/route_server/ReroutingService/reroute"
        ).value
        period = float(self.declare_parameter("period_s", 1.0).value)
        self.adjust = self.create_client(DynamicEdges, service)
        self.reroute = self.create_client(Trigger, reroute) if reroute else None
        self.sent: int | None = None
        self.timer = self.create_timer(period, self.tick)
        self.tick()

    def tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        try:
            i = self.schedule.index_at(now)
        except ValueError as exc:  # a schedule shorter than a week has gaps
            self.get_logger().warning(str(exc), throttle_duration_sec=60.0)
            return
        if i == self.sent or not self.adjust.service_is_ready():
            return
        _, weeks = self.schedule.folded(now)
        if weeks:
            self.get_logger().info(f"reusing the windows {weeks} local weeks on")
        future = self.adjust.call_async(to_msg(self.schedule.requests[i]))
        future.add_done_callback(lambda f, i=i: self.done(f, i))
        self.sent = i

    def done(self, future: Any, i: int) -> None:
        ok = future.result() is not None and future.result().success
        left = self.schedule.seconds_to_next(self.get_clock().now().nanoseconds)
        self.get_logger().info(f"window {i} sent: {'ok' if ok else 'FAILED'}, {left:.0f} s left")
        if not ok:
            self.sent = None  # try again at the next tick
        elif self.reroute is not None and self.reroute.service_is_ready():
            self.reroute.call_async(Trigger.Request())


def main() -> None:
    rclpy.init()
    node = WindowsSender()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
