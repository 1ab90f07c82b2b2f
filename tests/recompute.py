"""An independent check of a plan: every figure recomputed from the request alone.

Shares no code with the planner: lengths, congestion, shortest paths (networkx), the
flows of a fleet plan and the traffic each traversal meets, and handling are derived
here from DESIGN.md's cost model and the plan's own paths.
"""

from __future__ import annotations

import math
from collections import Counter

import networkx as nx
import pytest

DEFAULTS = {"alpha": 0.5, "beta": 0.05, "gamma": 1.0, "delta": 0.5, "default_capacity": 20.0, "speed": 1.0,
            "agv_traffic": 1.0}
approx = lambda x: pytest.approx(x, rel=1e-9, abs=1e-9)  # noqa: E731


def _cost_model(req: dict) -> dict:
    return {**DEFAULTS, **req.get("cost_model", {})}


def _edge_figures(req: dict) -> list[dict]:
    cm = _cost_model(req)
    nodes = {n["id"]: n for n in req["warehouse"]["nodes"]}
    out = []
    for e in req["warehouse"]["edges"]:
        a, b = nodes[e["source"]], nodes[e["target"]]
        length = e.get("length")
        if length is None:
            length = abs(a["x"] - b["x"]) + abs(a["y"] - b["y"]) + abs(a.get("z", 0) - b.get("z", 0))
        t = e.get("free_flow_time", length / cm["speed"])
        cap = e.get("capacity", cm["default_capacity"])
        tc = e.get("traffic", 0.0)
        out.append({**e, "length": length, "time": t, "cap": cap, "tc": tc, "con": t * cm["delta"] * tc / cap})
    return out


def _position_node(agv: dict) -> str | None:
    """The node an AGV on an edge starts from, as the service names it."""
    return f"{agv['id']}@position" if isinstance(agv.get("position"), dict) else None


def _rest_of_edge(agv: dict, edges: list[dict], cm: dict) -> dict:
    """The part of the edge an AGV is on that it still drives: length, time and congestion
    pro rata, its traffic."""
    (u, v), off = agv["position"]["edge"], agv["position"]["offset"]
    i = next(k for k, e in enumerate(edges) if (e["source"], e["target"]) == (u, v)
             or (not e.get("directed") and (e["target"], e["source"]) == (u, v)))
    e = edges[i]
    share = (e["length"] - off) / e["length"] if e["length"] > 0 else 0.0
    t = e["time"] * share
    return {"index": i, "target": v, "length": e["length"] - off, "time": t, "tc": e["tc"], "cap": e["cap"],
            "con": t * cm["delta"] * e["tc"] / e["cap"]}


def _metric(req: dict) -> str:
    if req.get("metric"):
        return req["metric"]
    return "graph" if "warehouse" in req else ("matrix" if "matrix" in req else "euclidean")


def check_answer(req: dict, response) -> None:
    """An HTTP answer to ``req`` is a plan that recomputes (:func:`check_plan`), or a 422
    whose error names the field."""
    if response.status_code == 422:
        assert response.json()["error"]["field"], response.text
        return
    assert response.status_code == 200, response.text
    check_plan(req, response.json())


def check_plan(req: dict, resp: dict) -> None:
    """Assert that the response is a valid plan whose figures follow from ``req``."""
    cm = _cost_model(req)
    cargo = {c["id"]: c for c in req["cargo"]}
    index = {c["id"]: k for k, c in enumerate(req["cargo"], start=1)}
    agvs = {a["id"]: a for a in req.get("agvs") or []}
    fleet = "agvs" in req and req["agvs"] is not None
    metric = _metric(req)
    graph = metric == "graph"
    clock = ("service_time" in req.get("cost_model", {}) or any("service_time" in c for c in req["cargo"])
             or "duration" in (req.get("matrix") or {}) or any(c.get("window") for c in req["cargo"])
             or any(a.get("shift") or a.get("available_at") is not None for a in agvs.values())
             or any(c.get("deliver_to") is not None for c in req["cargo"]))

    # Every cargo exactly once: on a route or unassigned; a transport order's id twice on
    # one route (its pick, then its drop).
    served = [s for r in resp["routes"] for s in dict.fromkeys(r["stops"] + r.get("on_board", []))]
    left = [u["id"] for u in resp.get("unassigned", [])]
    assert sorted(map(str, served + left)) == sorted(map(str, cargo)), "every cargo exactly once"
    for r in resp["routes"]:
        carried = set(r.get("on_board", []))
        for cid, times in Counter(r["stops"]).items():
            order = cargo[cid].get("deliver_to") is not None
            assert times == (2 if order and cid not in carried else 1), f"{cid!r}: pick (and drop) once"
            assert cid not in carried or order, f"{cid!r} on board is visited only if it is a transport order"
    if not fleet:  # one AGV, 0, that drives only if it serves something; only windows leave cargo out
        assert [r["agv"] for r in resp["routes"]] == ([0] if served else [])
        windows = any(c.get("window") or c.get("deliver_window") for c in req["cargo"])
        assert not left or windows and {u["reason"] for u in resp["unassigned"]} <= {"time_window", "fleet_capacity"}
    assert len({r["agv"] for r in resp["routes"]}) == len(resp["routes"]), "one route per AGV"

    def terminal(route: dict, which: str):
        if not fleet:
            return req.get("depot")
        agv = agvs[route["agv"]]
        pos = agv.get("position")
        if isinstance(pos, dict):  # on an edge: it starts at its own node, ends by default at the edge's end
            return _position_node(agv) if which == "start" else agv.get("end", pos["edge"][1])
        start = pos if pos is not None else agv.get("start", req.get("depot"))
        if which == "start" or agv.get("end") is None:
            return start if start is not None else req.get("depot")
        return agv["end"]

    def places(route: dict) -> list:
        """The location (node id, point or matrix row) of each leg end along the route: a
        transport order's first stop is its pick, the second its drop."""
        out, seen = [terminal(route, "start")], set(route.get("on_board", []))
        for name in route["stops"]:
            c = cargo[name]
            out.append(c["deliver_to"] if name in seen else c.get("node", c))
            seen.add(name)
        return [*out, terminal(route, "end")]

    if graph:
        edges = _edge_figures(req)
        g = nx.DiGraph()
        g.add_nodes_from(n["id"] for n in req["warehouse"]["nodes"])  # a stop may lie on a node with no edge
        for e in edges:
            for u, v in [(e["source"], e["target"])] + ([] if e.get("directed") else [(e["target"], e["source"])]):
                w = e["length"] + e["con"]
                if not g.has_edge(u, v) or g[u][v]["weight"] > w:
                    g.add_edge(u, v, weight=w)
        # Flows: traversals of each request edge by each route, from the reported paths (the
        # rest of the edge an AGV starts on is its own: it meets no other route's flow).
        flow = {r["agv"]: Counter(le["edge"] for leg in r["legs"] for le in leg["edges"]
                                  if le["source"] != _position_node(agvs.get(r["agv"], {})))
                for r in resp["routes"]}
        total = sum(flow.values(), Counter())

    def attrs(name):
        if name in cargo:
            c = cargo[name]
            return c.get("size", 0.0), c.get("weight", 0.0), c.get("special", 1.0)
        return 0.0, 0.0, 1.0

    for route in resp["routes"]:
        stops = route["stops"]
        carried = route.get("on_board", [])
        assert stops or carried or _position_node(agvs.get(route["agv"], {})), "only AGVs that move are listed"
        if fleet:
            agv = agvs[route["agv"]]
            assert carried == agv.get("on_board", []), "the cargo on board, as the request says"
            committed = agv.get("committed", [])
            assert stops[:len(committed)] == committed, "committed stops first, in their order"
        names = [(leg["from"], leg["to"]) for leg in route["legs"]]
        seq = [names[0][0], *stops, names[-1][1]]
        assert names == list(zip(seq[:-1], seq[1:]))
        start, end = terminal(route, "start"), terminal(route, "end")
        assert seq[0] == ("depot" if start == req.get("depot") else "start")
        assert seq[-1] == ("depot" if end == req.get("depot") else "end")
        ends = places(route)
        for k, leg in enumerate(route["legs"]):
            a, b = ends[k], ends[k + 1]
            if graph:
                path, legs_edges = leg["path"], leg["edges"]
                assert path[0] == a and path[-1] == b
                assert len(legs_edges) == len(path) - 1
                d = con = induced = 0.0
                for (u, v), le in zip(zip(path[:-1], path[1:]), legs_edges):
                    e = edges[le["edge"]]
                    if u == _position_node(agvs.get(route["agv"], {})):  # the rest of the edge it is on
                        e = _rest_of_edge(agvs[route["agv"]], edges, cm)
                        assert (le["edge"], v) == (e["index"], e["target"]), "it first finishes its edge"
                        assert le["length"] == approx(e["length"]) and le["traffic"] == approx(e["tc"])
                        assert le["congestion"] == approx(e["con"])
                        d += e["length"]
                        con += le["congestion"]
                        continue
                    ok = (e["source"], e["target"]) == (u, v) or (
                        not e.get("directed") and (e["target"], e["source"]) == (u, v))
                    assert ok, f"leg uses edge {le['edge']} that does not join {u}->{v}"
                    others = total[le["edge"]] - flow[route["agv"]][le["edge"]]
                    traffic = e["tc"] + cm["agv_traffic"] * others
                    assert le["length"] == approx(e["length"]) and le["traffic"] == approx(traffic)
                    assert le["congestion"] == approx(e["time"] * cm["delta"] * traffic / e["cap"])
                    d += e["length"]
                    con += le["congestion"]
                    induced += e["time"] * cm["delta"] * cm["agv_traffic"] * others / e["cap"]
                if not fleet:
                    best = nx.shortest_path_length(g, a, b, weight="weight")
                    assert d + con == approx(best), "leg is a cheapest path"
                elif a != b and a in g:
                    assert nx.has_path(g, a, b)
            elif metric == "matrix":
                i = 0 if leg["from"] not in cargo else index[leg["from"]]
                j = 0 if leg["to"] not in cargo else index[leg["to"]]
                d = req["matrix"]["distance"][i][j] if i != j else 0.0
                given = req["matrix"].get("congestion")
                con = given[i][j] if given and i != j else 0.0
                induced = 0.0
            else:
                diff = [a.get(k, 0.0) - b.get(k, 0.0) for k in ("x", "y", "z")]
                d = sum(map(abs, diff)) if metric == "manhattan" else math.sqrt(sum(x * x for x in diff))
                con = induced = 0.0
            (s1, w1, c1), (s2, w2, c2) = attrs(leg["from"]), attrs(leg["to"])
            handling = (d + cm["alpha"] * (s1 + s2) / 2 + cm["beta"] * (w1 + w2) / 2) / (cm["gamma"] * (c1 + c2) / 2)
            assert leg["distance"] == approx(d)
            assert leg["congestion"] == approx(con)
            assert leg["induced_congestion"] == approx(induced)
            assert leg["handling"] == approx(handling)
            assert leg["cost"] == approx(handling + con)
        for key in ("distance", "congestion", "induced_congestion"):
            assert route[key] == approx(sum(leg[key] for leg in route["legs"]))
        late_cost = _check_clock(req, route, cargo, cm, edges if graph else None, clock)
        if cm.get("lateness", 0.0) > 0 and clock:
            assert route["late_cost"] == approx(late_cost)
        else:
            assert "late_cost" not in route
        assert route["cost"] == approx(sum(leg["cost"] for leg in route["legs"]) + late_cost)
        load = [cargo[s] for s in dict.fromkeys(stops + carried)]
        assert route["load"]["items"] == len(load)
        assert route["load"]["weight"] == approx(sum(c.get("weight", 0.0) for c in load))
        assert route["load"]["size"] == approx(sum(c.get("size", 0.0) for c in load))
        if fleet:
            cap = agvs[route["agv"]].get("capacity", {})
            orders = any(cargo[x].get("deliver_to") is not None for x in stops + carried)
            on_board = [v["load"] for v in route.get("visits") or []] if orders else \
                [route["load"]]  # with transport orders: what is on board after each visit
            for dim in ("weight", "size", "items"):
                if cap.get(dim) is not None:
                    assert max(x[dim] for x in on_board) <= cap[dim] + 1e-9, f"{route['agv']} over its {dim} capacity"
            limit = agvs[route["agv"]].get("max_distance")
            if limit is not None:
                assert route["distance"] <= limit + 1e-9

    totals = resp["totals"]
    for key in ("distance", "congestion", "induced_congestion", "cost"):
        assert totals[key] == approx(sum(r[key] for r in resp["routes"]))
    if clock:
        assert totals["makespan"] == approx(max((r["end_time"] for r in resp["routes"]), default=0.0))
        assert totals["wait"] == approx(sum(v["wait"] for r in resp["routes"] for v in r["visits"]))
        lateness = sum(v["late"] for r in resp["routes"] for v in r["visits"])
        if cm.get("lateness", 0.0) > 0:
            assert totals["lateness"] == approx(lateness)
            assert totals["late_cost"] == approx(sum(r["late_cost"] for r in resp["routes"]))
        else:
            assert totals["lateness"] == 0.0 and "late_cost" not in totals  # windows are hard
    else:
        assert not {"makespan", "wait", "lateness"} & set(totals), "no clock: no times"
    assert totals["agvs_used"] == len(resp["routes"])
    # The rest of the edge an AGV starts on counts as an edge of its own, driven once.
    rests = [_rest_of_edge(agvs[r["agv"]], edges, cm) for r in resp["routes"]
             if _position_node(agvs.get(r["agv"], {}))] if graph else []
    if graph and (total or rests):
        util = max([(edges[e]["tc"] + cm["agv_traffic"] * f) / edges[e]["cap"] for e, f in total.items()]
                   + [(x["tc"] + cm["agv_traffic"]) / x["cap"] for x in rests])
        assert totals["max_utilisation"] == approx(util)
    elif not graph:
        assert totals["max_utilisation"] is None
    _check_changes(req, resp, cm)


def _check_changes(req: dict, resp: dict, cm: dict) -> None:
    """Against a baseline given by its routes: every stop kept, moved, reordered (fewest
    stops whose moving gives the new order on an AGV), new or dropped, and the penalty."""
    base = (req.get("baseline") or {}).get("routes")
    if base is None:
        return
    def first(routes):  # cargo id -> (agv, rank), a transport order at its pick
        out = {}
        for r in routes:
            for i, cid in enumerate(dict.fromkeys(r["stops"])):
                out.setdefault(cid, (r["agv"], i))
        return out
    before, after = first(base), first(resp["routes"])
    kept = reordered = 0
    for r in resp["routes"]:
        ranks = [before[c][1] for c in dict.fromkeys(r["stops"]) if c in before and before[c][0] == r["agv"]]
        lis = [1] * len(ranks)  # a longest increasing subsequence, O(n^2) (the service sorts patiently)
        for i in range(len(ranks)):
            for j in range(i):
                if ranks[j] < ranks[i]:
                    lis[i] = max(lis[i], lis[j] + 1)
        kept += max(lis, default=0)
        reordered += len(ranks) - max(lis, default=0)
    moved = sum(1 for c, (agv, _) in after.items() if c in before and before[c][0] != agv)
    left = len(before.keys() & {u["id"] for u in resp.get("unassigned", []) if u["reason"] == "fleet_capacity"})
    expect = {"kept": kept, "moved": moved, "reordered": reordered, "new": len(after.keys() - before.keys()),
              "dropped": len(before.keys() - after.keys()), "unassigned": left}
    got = resp["changes"]
    assert {k: got[k] for k in expect} == expect
    assert got["penalty"] == approx(cm.get("change_penalty", 0.0) * (moved + left + 0.5 * reordered))


def _check_clock(req: dict, route: dict, cargo: dict, cm: dict, edges: list[dict] | None, clock: bool) -> float:
    """The route's times, from the request: each leg's travel time is its edges' free-flow
    times plus their congestion from the request's own traffic (or distance / speed plus
    the given congestion without a graph); the other routes' delay is expected, apart.
    Windows are hard, or soft with cost_model.lateness: returns the route's lateness cost."""
    if not clock:
        assert not {"visits", "start_time", "end_time"} & set(route), "no clock: no times"
        return 0.0
    soft = cm.get("lateness", 0.0)
    late_cost = 0.0
    given = (req.get("matrix") or {}).get("congestion")
    duration = (req.get("matrix") or {}).get("duration")
    index = {c["id"]: k for k, c in enumerate(req["cargo"], start=1)}

    def travel(leg: dict) -> float:
        if edges is not None:
            rest = _rest_of_edge(agv, edges, cm) if _position_node(agv) else None
            return sum((rest["time"] + rest["con"]) if le["source"] == _position_node(agv) else
                       edges[le["edge"]]["time"] + edges[le["edge"]]["con"] for le in leg["edges"])
        i, j = index.get(leg["from"], 0), index.get(leg["to"], 0)
        con = given[i][j] if given and i != j else 0.0
        if duration is not None:
            return (duration[i][j] if i != j else 0.0) + con
        return leg["distance"] / cm["speed"] + con

    carried = [cargo[c] for c in route.get("on_board", [])]
    agv = next((a for a in req.get("agvs") or [] if a["id"] == route["agv"]), {})
    pace = 1.0 / agv.get("speed", 1.0)
    shift = agv.get("shift") or {}
    now, delay = max(shift.get("start", 0.0), agv.get("available_at") or 0.0), 0.0
    weight, size = sum(c.get("weight", 0.0) for c in carried), sum(c.get("size", 0.0) for c in carried)
    assert route["start_time"] == now and [v["cargo"] for v in route["visits"]] == route["stops"]
    items, picked = len(carried), set(route.get("on_board", []))
    for leg, visit in zip(route["legs"], route["visits"]):
        c = cargo[visit["cargo"]]
        drop = visit["cargo"] in picked
        picked.add(visit["cargo"])
        now += pace * travel(leg)
        delay += leg["induced_congestion"]
        sign = -1 if drop else 1
        weight, size, items = weight + sign * c.get("weight", 0.0), size + sign * c.get("size", 0.0), items + sign
        default = req.get("cost_model", {}).get("service_time", 0.0)
        service = c.get("deliver_service_time" if drop else "service_time", default)
        window = c.get("deliver_window" if drop else "window") or {}
        start = max(now, window.get("ready", 0.0))  # an early AGV waits for the window
        late = max(0.0, start - window["due"]) if window.get("due") is not None else 0.0
        if not soft:
            assert late <= 1e-9, f"{visit['cargo']!r} starts after its window's due"
        late_cost += soft * c.get("priority", 1.0) * late
        assert visit["kind"] == ("drop" if drop else "pick")
        assert visit["arrival"] == approx(now) and visit["wait"] == approx(start - now)
        assert visit["start"] == approx(start) and visit["departure"] == approx(start + service)
        assert visit["expected_delay"] == approx(delay) and visit["late"] == approx(late if soft else 0.0)
        assert visit["load"] == {"weight": approx(weight), "size": approx(size), "items": items}
        now = start + service
    assert route["end_time"] == approx(now + pace * travel(route["legs"][-1]))
    if shift.get("end") is not None:
        assert route["end_time"] <= shift["end"] + 1e-9, "back after its shift's end"
    return late_cost
