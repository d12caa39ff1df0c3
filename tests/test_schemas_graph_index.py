"""GraphIndex: edges, neighbours and agent lookup of ring, complete and explicit graphs, and
a rebuilt index when the agents or the graph are reassigned."""

from __future__ import annotations

from rpbc_dist.schemas.scenario import Graph, parse_scenario


def _doc(n: int, graph: dict) -> dict:
    agents = [
        {"id": 10 + k, "kind": "point_mass", "dim": 2, "control_rate_hz": 100, "z0": [k, 0]}
        for k in range(n)
    ]
    return {"graph": graph, "agents": agents}


def test_ring_complete_explicit() -> None:
    ring = parse_scenario(_doc(4, {"topology": "ring"}))
    assert ring.edges() == [(10, 11), (11, 12), (12, 13), (10, 13)]
    assert ring.neighbours(10) == [11, 13] and ring.neighbours(12) == [11, 13]
    assert ring.directed_channels()[:2] == [(10, 11), (11, 10)]
    full = parse_scenario(_doc(4, {"topology": "complete"}))
    assert len(full.edges()) == 6 and full.neighbours(13) == [10, 11, 12]
    ex = parse_scenario(
        _doc(3, {"topology": "explicit", "edges": [[12, 10], [10, 12], [11, 10], [10, 11]]})
    )
    assert ex.edges() == [(10, 12), (10, 11)]  # de-duplicated, first occurrence order
    assert ex.neighbours(10) == [11, 12] and ex.neighbours(11) == [10]
    assert ex.agent(12).id == 12 and ex.formation_target(11)["x"] == 0.0


def test_reassignment_rebuilds_the_index() -> None:
    s = parse_scenario(_doc(4, {"topology": "ring"}))
    assert s.neighbours(10) == [11, 13]
    s.graph = Graph(topology="explicit", edges=[(10, 11), (11, 12), (12, 13)])
    assert s.neighbours(10) == [11] and len(s.edges()) == 3
    s.graph.edges = [(10, 13)]
    assert s.edges() == [(10, 13)] and s.neighbours(11) == []
    s.agents = s.agents[:2]
    assert s.agent(11).id == 11 and 12 not in [a.id for a in s.agents]
    s.agents[0].id = 99  # changed in place: agent() still finds it by a scan
    assert s.agent(99) is s.agents[0]
