"""An independent check of a plan: every figure recomputed from the request alone.

Shares no code with the planner: lengths, congestion, shortest paths (networkx) and
handling are derived here from DESIGN.md's cost model.
"""

from __future__ import annotations

import math

import networkx as nx
import pytest


def _edge_figures(req: dict) -> list[dict]:
    cm = {"alpha": 0.5, "beta": 0.05, "gamma": 1.0, "delta": 0.5, "default_capacity": 20.0, "speed": 1.0}
    cm.update(req.get("cost_model", {}))
    nodes = {n["id"]: n for n in req["warehouse"]["nodes"]}
    out = []
    for e in req["warehouse"]["edges"]:
        a, b = nodes[e["source"]], nodes[e["target"]]
        length = e.get("length")
        if length is None:
            length = abs(a["x"] - b["x"]) + abs(a["y"] - b["y"]) + abs(a.get("z", 0) - b.get("z", 0))
        t = e.get("free_flow_time", length / cm["speed"])
        con = t * cm["delta"] * e.get("traffic", 0.0) / e.get("capacity", cm["default_capacity"])
        out.append({**e, "length": length, "time": t, "con": con})
    return out


def check_plan(req: dict, resp: dict) -> None:
    """Assert that the response is a valid plan whose figures follow from ``req``."""
    cm = {"alpha": 0.5, "beta": 0.05, "gamma": 1.0, "delta": 0.5}
    cm.update(req.get("cost_model", {}))
    cargo = {c["id"]: c for c in req["cargo"]}
    (route,) = resp["routes"]
    assert sorted(map(str, route["stops"])) == sorted(map(str, cargo)), "every cargo exactly once"
    seq = ["depot", *route["stops"], "depot"]
    assert [(leg["from"], leg["to"]) for leg in route["legs"]] == list(zip(seq[:-1], seq[1:]))

    graph = "warehouse" in req and req.get("metric", "graph") == "graph"
    if graph:
        edges = _edge_figures(req)
        g = nx.DiGraph()
        for e in edges:
            for u, v in [(e["source"], e["target"])] + ([] if e.get("directed") else [(e["target"], e["source"])]):
                w = e["length"] + e["con"]
                if not g.has_edge(u, v) or g[u][v]["weight"] > w:
                    g.add_edge(u, v, weight=w)
    attrs = lambda s: (0.0, 0.0, 1.0) if s == "depot" else (  # noqa: E731
        cargo[s].get("size", 0.0), cargo[s].get("weight", 0.0), cargo[s].get("special", 1.0))
    where = lambda s: req["depot"] if s == "depot" else cargo[s].get("node", cargo[s])  # noqa: E731

    for leg in route["legs"]:
        if graph:
            path, legs_edges = leg["path"], leg["edges"]
            assert path[0] == where(leg["from"]) and path[-1] == where(leg["to"])
            assert len(legs_edges) == len(path) - 1
            d = con = 0.0
            for (u, v), le in zip(zip(path[:-1], path[1:]), legs_edges):
                e = edges[le["edge"]]
                ok = (e["source"], e["target"]) == (u, v) or (
                    not e.get("directed") and (e["target"], e["source"]) == (u, v))
                assert ok, f"leg uses edge {le['edge']} that does not join {u}->{v}"
                assert le["length"] == pytest.approx(e["length"]) and le["congestion"] == pytest.approx(e["con"])
                d += e["length"]
                con += e["con"]
            best = nx.shortest_path_length(g, where(leg["from"]), where(leg["to"]), weight="weight")
            assert d + con == pytest.approx(best, rel=1e-9, abs=1e-9), "leg is a cheapest path"
        else:
            a, b = where(leg["from"]), where(leg["to"])
            diff = [a.get(k, 0.0) - b.get(k, 0.0) for k in ("x", "y", "z")]
            if req.get("metric") == "manhattan":
                d = sum(map(abs, diff))
            else:
                d = math.sqrt(sum(x * x for x in diff))
            con = 0.0
        (s1, w1, c1), (s2, w2, c2) = attrs(leg["from"]), attrs(leg["to"])
        handling = (d + cm["alpha"] * (s1 + s2) / 2 + cm["beta"] * (w1 + w2) / 2) / (cm["gamma"] * (c1 + c2) / 2)
        assert leg["distance"] == pytest.approx(d, rel=1e-9, abs=1e-9)
        assert leg["congestion"] == pytest.approx(con, rel=1e-9, abs=1e-9)
        assert leg["handling"] == pytest.approx(handling, rel=1e-9, abs=1e-9)
        assert leg["cost"] == pytest.approx(handling + con, rel=1e-9, abs=1e-9)

    for key in ("distance", "congestion", "cost"):
        assert route[key] == pytest.approx(sum(leg[key] for leg in route["legs"]), rel=1e-9, abs=1e-9)
        assert resp["totals"][key] == pytest.approx(route[key], rel=1e-9, abs=1e-9)
