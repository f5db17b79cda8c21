"""The route server's replay: summed scorers, closed edges invalid, adjustments kept, Dijkstra."""

from __future__ import annotations

import itertools

import networkx as nx
import pytest

from pipeline.interfaces.nav2 import route_graph_geojson
from pipeline.model.route_replay import NoReplayRoute, RouteServer
from tests import lobby_events as le


def lobby_server() -> RouteServer:
    return RouteServer.load(route_graph_geojson(le.world(), {}, 35.0, overridable=True))


def test_unadjusted_routes_are_the_shortest_in_time() -> None:
    server = lobby_server()
    g = nx.MultiDiGraph()
    for e in server.edges:
        g.add_edge(e.start, e.end, key=e.id, w=e.metadata["abs_time_taken"])
    for a, b in itertools.permutations(sorted(server.nodes)[:8], 2):
        edges, cost = server.route(a, b)
        assert [edges[0].start, *(e.end for e in edges)][-1] == b
        assert cost == pytest.approx(nx.dijkstra_path_length(g, a, b, weight="w"), rel=1e-6)


def test_adjustments_add_to_the_time_and_persist_until_overwritten() -> None:
    server = lobby_server()
    e = server.edges[0]
    base = server.score(e)
    assert base is not None
    assert base == pytest.approx(e.metadata["abs_time_taken"], rel=1e-6)
    server.adjust(
        {"closed_edges": [], "opened_edges": [], "adjust_edges": [{"edgeid": e.id, "cost": 7.5}]}
    )
    assert server.score(e) == pytest.approx(base + 7.5, rel=1e-6)
    server.adjust({"closed_edges": [], "opened_edges": [], "adjust_edges": []})  # no reset
    assert server.score(e) == pytest.approx(base + 7.5, rel=1e-6)
    server.adjust(
        {"closed_edges": [], "opened_edges": [], "adjust_edges": [{"edgeid": e.id, "cost": -1.0}]}
    )
    assert server.score(e) == pytest.approx(base - 1.0, rel=1e-6)


def test_a_closed_edge_is_avoided_until_opened() -> None:
    server = lobby_server()
    detours = 0
    for a, b in itertools.permutations(sorted(server.nodes)[:10], 2):
        edges, cost = server.route(a, b)
        last = edges[-1].id
        server.adjust({"closed_edges": [last], "opened_edges": [], "adjust_edges": []})
        assert server.score(edges[-1]) is None
        try:
            other, other_cost = server.route(a, b)
        except NoReplayRoute:  # the closed edge was the only way into b
            other = []
        else:
            assert last not in [e.id for e in other] and other_cost >= cost
            detours += 1
        server.adjust({"closed_edges": [], "opened_edges": [last], "adjust_edges": []})
        assert [e.id for e in server.route(a, b)[0]] == [e.id for e in edges]
    assert detours > 0


def test_an_edge_not_overridable_keeps_its_file_cost() -> None:
    graph = route_graph_geojson(le.world(), {}, 35.0, overridable=False)
    server = RouteServer.load(graph)
    e = server.edges[0]
    server.adjust(
        {
            "closed_edges": [e.id],
            "opened_edges": [],
            "adjust_edges": [{"edgeid": e.id, "cost": 99.0}],
        }
    )
    assert server.score(e) == pytest.approx(e.cost, rel=1e-6)  # no scorer runs on it


def test_time_scorer_falls_back_to_the_speed_limit() -> None:
    server = lobby_server()
    e = server.edges[0]
    e.metadata.pop("abs_time_taken")
    assert server.score(e) == pytest.approx(e.length_m / e.metadata["abs_speed_limit"], rel=1e-6)
    e.metadata.pop("abs_speed_limit")
    assert server.score(e) == pytest.approx(e.length_m / server.max_vel, rel=1e-6)
