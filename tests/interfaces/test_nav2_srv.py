"""DynamicEdges requests against navigation2's own definitions: CDR through rosbags and back,
uint16 ids checked before encoding, the ros2 service call line."""

from __future__ import annotations

import shlex
from typing import Any

import numpy as np
import pytest
import yaml

from pipeline.core.paths import SCHEMAS
from pipeline.interfaces.nav2 import Nav2ExportError
from pipeline.interfaces.nav2_srv import (
    decode_request,
    definitions,
    encode_request,
    service_call_line,
)


def request(ids: list[int], costs: list[float]) -> dict[str, Any]:
    return {
        "closed_edges": ids[:1],
        "opened_edges": ids[1:2],
        "adjust_edges": [{"edgeid": e, "cost": c} for e, c in zip(ids, costs, strict=True)],
    }


def test_the_definitions_are_navigation2s() -> None:
    srv, msg = definitions()
    assert srv.splitlines()[:3] == [
        "uint16[] closed_edges",
        "uint16[] opened_edges",
        "EdgeCost[] adjust_edges",
    ]
    assert "---\nbool success" in srv and "uint16 edgeid\nfloat32 cost" in msg
    assert (
        "b6a5387d6823de6eb8008da995a72086e8ace1e5" in (SCHEMAS / "ros2" / "SOURCE.md").read_text()
    )


def test_requests_round_trip_through_cdr() -> None:
    rng = np.random.default_rng(0)
    for n in (0, 1, 7, 300):
        ids = sorted(int(i) for i in rng.choice(65536, size=n, replace=False))
        costs = [float(c) for c in rng.normal(0, 50, size=n)]
        req = request(ids, costs)
        raw = encode_request(req)
        back = decode_request(raw)
        assert back["closed_edges"] == req["closed_edges"]
        assert back["opened_edges"] == req["opened_edges"]
        assert [a["edgeid"] for a in back["adjust_edges"]] == ids
        assert [a["cost"] for a in back["adjust_edges"]] == [float(np.float32(c)) for c in costs]
        # CDR: 4-byte encapsulation header, then three sequences of a uint32 length each
        assert raw[:4] == b"\x00\x01\x00\x00" and len(raw) >= 4 + 12 + 8 * n


@pytest.mark.parametrize("bad", [65536, -1, 70000, 2**30, True, 3.0])
def test_ids_outside_uint16_are_refused_before_encoding(bad: object) -> None:
    for where in ("closed_edges", "opened_edges"):
        req: dict[str, Any] = {"closed_edges": [], "opened_edges": [], "adjust_edges": []}
        req[where] = [bad]
        with pytest.raises(Nav2ExportError, match=f"{where} edge id .* outside 0..65535"):
            encode_request(req)
    req = {"closed_edges": [], "opened_edges": [], "adjust_edges": [{"edgeid": bad, "cost": 1.0}]}
    with pytest.raises(Nav2ExportError, match="uint16"):
        encode_request(req)
    assert np.asarray([70000]).astype(np.uint16)[0] == 4464  # what an unchecked cast would send


@pytest.mark.parametrize("cost", [float("nan"), float("inf"), 1e39, "1.0", None])
def test_costs_that_float32_cannot_carry_are_refused(cost: object) -> None:
    req = {"closed_edges": [], "opened_edges": [], "adjust_edges": [{"edgeid": 1, "cost": cost}]}
    with pytest.raises(Nav2ExportError, match="cost"):
        encode_request(req)


def test_the_service_call_line_sends_the_request() -> None:
    req = request([3, 9, 12], [1.5, -2.25, 0.0])
    words = shlex.split(service_call_line(req))  # as a POSIX shell splits the line
    assert words[:5] == [
        "ros2",
        "service",
        "call",
        "/route_server/DynamicEdgesScorer/adjust_edges",
        "nav2_msgs/srv/DynamicEdges",
    ]
    assert len(words) == 6 and yaml.safe_load(words[5]) == req  # ros2 reads it as YAML
