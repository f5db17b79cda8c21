"""nav2_msgs/srv/DynamicEdges requests: checked against the vendored definitions, CDR through rosbags.

The definitions are navigation2's own (``schemas/ros2/nav2_msgs``, upstream commit in
``schemas/ros2/SOURCE.md``): ``uint16[] closed_edges``, ``uint16[] opened_edges``,
``EdgeCost[] adjust_edges`` (``uint16 edgeid``, ``float32 cost``). A request here is the JSON
form windows.json holds (lists of ints, a list of ``{"edgeid", "cost"}``). Edge ids outside
0..65535 are refused with a reason before anything is encoded: a NumPy cast to uint16 would wrap
them silently onto other edges.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pipeline.core.paths import SCHEMAS
from pipeline.interfaces.nav2 import Nav2ExportError

__all__ = [
    "EDGE_COST",
    "REQUEST",
    "SERVICE",
    "SERVICE_TYPE",
    "UINT16_MAX",
    "check_request",
    "decode_request",
    "encode_request",
    "service_call_line",
]

UINT16_MAX = 65535
SERVICE = "/route_server/DynamicEdgesScorer/adjust_edges"
SERVICE_TYPE = "nav2_msgs/srv/DynamicEdges"
EDGE_COST = "nav2_msgs/msg/EdgeCost"
# rosbags keeps message types under <pkg>/msg/; the request part of the .srv is parsed under
# this name so that its relative `EdgeCost` resolves to nav2_msgs/msg/EdgeCost as rosidl does
REQUEST = "nav2_msgs/msg/DynamicEdges_Request"
_ROS2 = SCHEMAS / "ros2"
_ID_FIELDS = ("closed_edges", "opened_edges")
_F32_MAX = float(np.finfo(np.float32).max)


def definitions() -> tuple[str, str]:
    """(DynamicEdges.srv, EdgeCost.msg) as vendored."""
    srv = (_ROS2 / "nav2_msgs" / "srv" / "DynamicEdges.srv").read_text()
    msg = (_ROS2 / "nav2_msgs" / "msg" / "EdgeCost.msg").read_text()
    return srv, msg


@cache
def typestore() -> Typestore:
    """A typestore holding EdgeCost and the request part of DynamicEdges, nothing else."""
    srv, msg = definitions()
    request_text = srv.split("\n---", 1)[0] + "\n"
    store = get_typestore(Stores.EMPTY)
    types = get_types_from_msg(msg, EDGE_COST)
    types.update(get_types_from_msg(request_text, REQUEST))
    store.register(types)
    return store


def check_request(req: dict[str, Any], where: str = "request") -> None:
    """Nav2ExportError naming ``where`` and the fault if ``req`` does not fit the definition."""
    if set(req) != {"closed_edges", "opened_edges", "adjust_edges"}:
        raise Nav2ExportError(f"{where}: keys must be closed_edges, opened_edges, adjust_edges")
    ids: list[tuple[str, object]] = [(f, e) for f in _ID_FIELDS for e in req[f]]
    for i, adj in enumerate(req["adjust_edges"]):
        if not isinstance(adj, dict) or set(adj) != {"edgeid", "cost"}:
            raise Nav2ExportError(f"{where}: adjust_edges[{i}] must be {{edgeid, cost}}")
        ids.append(("adjust_edges", adj["edgeid"]))
        cost = adj["cost"]
        if isinstance(cost, bool) or not isinstance(cost, int | float) or not math.isfinite(cost):
            raise Nav2ExportError(f"{where}: adjust_edges[{i}].cost {cost!r} is not finite")
        if abs(cost) > _F32_MAX:
            raise Nav2ExportError(f"{where}: adjust_edges[{i}].cost {cost!r} exceeds float32")
    for field, e in ids:
        if isinstance(e, bool) or not isinstance(e, int) or not 0 <= e <= UINT16_MAX:
            raise Nav2ExportError(
                f"{where}: {field} edge id {e!r} is outside 0..{UINT16_MAX} (uint16): the route "
                "server could not be told about that edge"
            )


def encode_request(req: dict[str, Any], where: str = "request") -> bytes:
    """The request as ROS 2 CDR (little endian) bytes, checked first (:func:`check_request`)."""
    check_request(req, where)
    store = typestore()
    req_t, cost_t = store.types[REQUEST], store.types[EDGE_COST]
    msg = req_t(
        closed_edges=np.asarray(req["closed_edges"], dtype=np.uint16),
        opened_edges=np.asarray(req["opened_edges"], dtype=np.uint16),
        adjust_edges=[cost_t(edgeid=a["edgeid"], cost=a["cost"]) for a in req["adjust_edges"]],
    )
    return bytes(store.serialize_cdr(msg, REQUEST))


def decode_request(raw: bytes) -> dict[str, Any]:
    """CDR bytes back to the JSON form (costs as float32 values widened to float)."""
    msg: Any = typestore().deserialize_cdr(raw, REQUEST)
    return {
        "closed_edges": [int(e) for e in msg.closed_edges],
        "opened_edges": [int(e) for e in msg.opened_edges],
        "adjust_edges": [
            {"edgeid": int(a.edgeid), "cost": float(np.float32(a.cost))} for a in msg.adjust_edges
        ],
    }


def _yaml_list(xs: list[Any]) -> str:
    return "[" + ", ".join(xs) + "]"


def service_call_line(req: dict[str, Any], service: str = SERVICE) -> str:
    """The ``ros2 service call`` command that sends ``req`` (checked), as one shell line."""
    check_request(req)
    adjust = [f"{{edgeid: {a['edgeid']}, cost: {float(a['cost'])!r}}}" for a in req["adjust_edges"]]
    body = (
        f"{{closed_edges: {_yaml_list([str(e) for e in req['closed_edges']])}, "
        f"opened_edges: {_yaml_list([str(e) for e in req['opened_edges']])}, "
        f"adjust_edges: {_yaml_list(adjust)}}}"
    )
    return f"ros2 service call {service} {SERVICE_TYPE} '{body}'"
