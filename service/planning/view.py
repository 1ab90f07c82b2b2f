"""A picture of a plan: SVG, one panel per level, drawn from the request and the response.

Edges are shaded by utilisation ((traffic + agv_traffic x traversals) / capacity, as the
response's figures give it), each route is one ``<path class="route">`` in its own
colour with arrows along it, stops are numbered in visiting order (a transport order's
drop as a square where it is dropped), lifts (edges between
levels) are marked, and a legend gives cost, congestion and each AGV. A plan without a
graph is drawn in the plane from the stops' coordinates. The output depends only on its
inputs (no clock, no randomness): the same plan gives the same SVG.
"""

from __future__ import annotations

import math
from collections import Counter
from html import escape

from service.domain.schemas import PlanRequest, PlanResponse

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
           "#bcbd22", "#7f7f7f", "#393b79", "#637939"]
PANEL = 420.0  # panel width and height in px
PAD = 28.0
LEGEND_H = 34.0


def _fmt(x: float) -> str:
    return f"{x:.1f}"


def _utilisation_colour(u: float) -> str:
    """Grey below 0.5, then yellow to red as utilisation goes to 2 and beyond."""
    if u < 0.5:
        return "#c8c8c8"
    t = min(1.0, (u - 0.5) / 1.5)
    r, g, b = 250, int(200 - 170 * t), int(60 - 40 * t)
    return f"#{r:02x}{g:02x}{b:02x}"


class _Frame:
    """Maps plan coordinates (x, y) into one panel's pixels, the same scale for all panels;
    a panel is PANEL wide (at most) and as tall as the plan's aspect asks."""

    def __init__(self, xs: list[float], ys: list[float], panels: int):
        self.x0, self.y0 = min(xs), min(ys)
        span_x, span_y = max(xs) - self.x0, max(ys) - self.y0
        span = max(span_x, span_y) or 1.0
        self.scale = (PANEL - 2 * PAD) / span
        self.height = max(span_y * self.scale + 2 * PAD + 16, 120.0)
        self.panels = panels

    def at(self, panel: int, x: float, y: float) -> tuple[float, float]:
        return (panel * PANEL + PAD + (x - self.x0) * self.scale,
                LEGEND_H + self.height - PAD - (y - self.y0) * self.scale)


def render(request: PlanRequest, response: PlanResponse) -> str:
    """The plan as an SVG document (text)."""
    if request.warehouse is not None and response.routes and response.routes[0].legs[0].path is not None:
        return _render_graph(request, response)
    return _render_plane(request, response)


def _legend(response: PlanResponse, width: float, height: float, colours: dict) -> list[str]:
    t = response.totals
    util = "" if t.max_utilisation is None else f" · max utilisation {t.max_utilisation:.2f}"
    head = (f"cost {t.cost:.2f} · distance {t.distance:.1f} · congestion {t.congestion:.2f} "
            f"(induced {t.induced_congestion:.2f}){util} · AGVs {t.agvs_used}")
    if t.makespan is not None:
        head += f" · makespan {t.makespan:.1f}"
    # The totals on the first line, the key on the second: side by side they ran into
    # each other on one-level plans.
    out = [f'<text class="totals" x="{PAD}" y="15" font-size="13" font-weight="bold">{escape(head)}</text>',
           f'<text class="key" x="{PAD}" y="29" font-size="10" fill="#555">&#9632; depot or AGV end '
           f'&#160; &#9633; lift &#160; numbered: stops (a square: a drop) &#160; edges: grey below utilisation 0.5, '
           f'yellow to red up to 2</text>']
    y = height - 8 - 16 * (len(response.routes) - 1)
    for route in response.routes:
        c = colours[str(route.agv)]
        out.append(f'<rect x="{PAD}" y="{_fmt(y - 9)}" width="14" height="10" fill="{c}"/>')
        text = (f"AGV {route.agv}: {len(route.stops)} stops, cost {route.cost:.2f}, congestion "
                f"{route.congestion:.2f} (induced {route.induced_congestion:.2f})")
        out.append(f'<text class="agv" x="{PAD + 20}" y="{_fmt(y)}" font-size="12">{escape(text)}</text>')
        y += 16
    if response.unassigned:
        out.append(f'<text x="{width - PAD}" y="{_fmt(height - 8)}" font-size="12" text-anchor="end">'
                   f'{len(response.unassigned)} cargo unassigned</text>')
    return out


_ROW = 18.0  # one AGV's row of the timeline
_LABEL = 70.0  # room for its name


def _timeline(request: PlanRequest, response: PlanResponse, top: float, width: float,
              colours: dict) -> tuple[list[str], float]:
    """With a clock: one row per AGV on a shared time axis, 0 to the makespan: driving
    (pale), waiting (grey) and service (solid) in the route's colour, each served cargo's
    window as a bracket under its row, and any lateness in red. Nothing without one."""
    makespan = response.totals.makespan
    if makespan is None or not response.routes:
        return [], 0.0
    x0, x1 = PAD + _LABEL, width - PAD
    scale = (x1 - x0) / (makespan or 1.0)
    at = lambda t: x0 + t * scale  # noqa: E731
    out = [f'<g class="timeline"><text x="{PAD}" y="{_fmt(top + 12)}" font-size="11" fill="#555">time</text>',
           f'<text x="{_fmt(x0)}" y="{_fmt(top + 12)}" font-size="10" fill="#555">0</text>',
           f'<text x="{_fmt(x1)}" y="{_fmt(top + 12)}" font-size="10" text-anchor="end" fill="#555">'
           f'{makespan:.1f}</text>']
    windows = {(cg.id, False): cg.window for cg in request.cargo if cg.window is not None}
    windows |= {(cg.id, True): cg.deliver_window for cg in request.cargo if cg.deliver_window is not None}
    y = top + 18
    for route in response.routes:
        c = colours[str(route.agv)]
        out.append(f'<text x="{PAD}" y="{_fmt(y + 11)}" font-size="10">{escape(str(route.agv))}</text>')
        spans = []
        clock = route.start_time or 0.0
        for visit in route.visits or []:
            spans += [("drive", clock, visit.arrival), ("wait", visit.arrival, visit.start),
                      ("service", visit.start, visit.departure)]
            clock = visit.departure
        spans.append(("drive", clock, route.end_time if route.end_time is not None else clock))
        for visit in route.visits or []:
            window = windows.get((visit.cargo, visit.kind == "drop"))
            if window is not None:
                out.append(_bracket(at(window.ready), at(min(window.due if window.due is not None else makespan,
                                                              makespan)), y + _ROW - 3, visit.cargo))
            if visit.late > 0:
                spans.append(("late", visit.start - visit.late, visit.start))
        for kind, a, b in spans:
            if b <= a:
                continue
            fill = {"drive": f'fill="{c}" fill-opacity="0.3"', "wait": 'fill="#bbbbbb"', "service": f'fill="{c}"',
                    "late": 'fill="#d62728"'}
            out.append(f'<rect class="{kind}" data-agv="{escape(str(route.agv))}" x="{_fmt(at(a))}" '
                       f'y="{_fmt(y + 2)}" width="{at(b) - at(a):.2f}" height="{_fmt(_ROW - 6)}" {fill[kind]}/>')
        y += _ROW
    out.append("</g>")
    return out, 18 + _ROW * len(response.routes)


def _visits(route) -> list[tuple[object, bool]]:
    """(cargo id, is a drop) per stop, as the route's visits say (a plan with transport
    orders always has a clock); all picks without visits."""
    if route.visits is not None:
        return [(v.cargo, v.kind == "drop") for v in route.visits]
    return [(stop, False) for stop in route.stops]


def _stop_mark(x: float, y: float, colour: str, order: int, drop: bool) -> str:
    """A stop's numbered mark: a circle for a pick, a square for a transport order's drop."""
    shape = (f'<rect class="stop drop" x="{_fmt(x - 6)}" y="{_fmt(y - 6)}" width="12" height="12"' if drop else
             f'<circle class="stop" cx="{_fmt(x)}" cy="{_fmt(y)}" r="6.5"')
    return (f'{shape} fill="white" stroke="{colour}" stroke-width="1.8"/><text x="{_fmt(x)}" y="{_fmt(y + 3.2)}" '
            f'font-size="8" text-anchor="middle" fill="{colour}">{order}</text>')


def _bracket(a: float, b: float, y: float, cargo) -> str:
    """A window [a, b] on the time axis: a line with a tick at each end."""
    return (f'<path class="window" data-cargo="{escape(str(cargo))}" d="M{_fmt(a)},{_fmt(y - 3)} v3 '
            f'H{_fmt(max(a, b))} v-3" fill="none" stroke="#333" stroke-width="0.8"/>')


def _svg(width: float, height: float, response: PlanResponse, body: list[str]) -> str:
    t = response.totals
    attrs = (f'data-cost="{t.cost:.6f}" data-distance="{t.distance:.6f}" data-congestion="{t.congestion:.6f}" '
             f'data-induced="{t.induced_congestion:.6f}" data-routes="{len(response.routes)}" '
             f'data-plan-id="{escape(response.plan_id)}"')
    arrow = ('<defs><marker id="arrow" viewBox="0 0 10 10" refX="5" refY="5" markerWidth="5" markerHeight="5" '
             'orient="auto"><path d="M0,1 L9,5 L0,9 z" fill="context-stroke"/></marker></defs>')
    return "\n".join([
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_fmt(width)}" height="{_fmt(height)}" '
        f'viewBox="0 0 {_fmt(width)} {_fmt(height)}" font-family="sans-serif" {attrs}>',
        arrow, f'<rect width="{_fmt(width)}" height="{_fmt(height)}" fill="white"/>', *body, "</svg>", ""])


def _colours(response: PlanResponse) -> dict[str, str]:
    return {str(r.agv): PALETTE[k % len(PALETTE)] for k, r in enumerate(response.routes)}


def _render_graph(request: PlanRequest, response: PlanResponse) -> str:
    wh = request.warehouse
    assert wh is not None
    nodes = {n.id: n for n in wh.nodes}
    levels = sorted({n.z for n in wh.nodes})
    level = {z: k for k, z in enumerate(levels)}
    frame = _Frame([n.x for n in wh.nodes], [n.y for n in wh.nodes], len(levels))
    kappa = request.cost_model.agv_traffic
    traversals: Counter = Counter()
    for route in response.routes:
        for leg in route.legs:
            traversals.update(e.edge for e in leg.edges or [])
    capacity = request.cost_model.default_capacity
    colours = _colours(response)
    cargo_node = {c.id: c.node for c in request.cargo}
    deliver_to = {c.id: c.deliver_to for c in request.cargo}
    width = PANEL * len(levels)
    timeline, timeline_h = _timeline(request, response, LEGEND_H + frame.height, width, colours)
    height = LEGEND_H + frame.height + timeline_h + 20 + 16 * len(response.routes)
    body: list[str] = [*timeline]
    for k, z in enumerate(levels):
        x0 = k * PANEL
        body.append(f'<rect class="level" x="{_fmt(x0 + 4)}" y="{_fmt(LEGEND_H)}" width="{_fmt(PANEL - 8)}" '
                    f'height="{_fmt(frame.height - 8)}" fill="none" stroke="#eeeeee"/>')
        body.append(f'<text x="{_fmt(x0 + PAD)}" y="{_fmt(LEGEND_H + 16)}" font-size="12" fill="#555">'
                    f'level z = {z:g}</text>')
    # Edges, shaded by utilisation; lifts as marks at both ends.
    lifts: set[tuple[int, float, float]] = set()
    for i, e in enumerate(wh.edges):
        a, b = nodes[e.source], nodes[e.target]
        u = ((e.traffic or 0.0) + kappa * traversals[i]) / (e.capacity or capacity)
        if a.z != b.z:
            lifts.update({(level[a.z], a.x, a.y), (level[b.z], b.x, b.y)})
            continue
        (x1, y1), (x2, y2) = frame.at(level[a.z], a.x, a.y), frame.at(level[b.z], b.x, b.y)
        width_px = 1.2 if traversals[i] == 0 else 2.2
        body.append(f'<line class="edge" x1="{_fmt(x1)}" y1="{_fmt(y1)}" x2="{_fmt(x2)}" y2="{_fmt(y2)}" '
                    f'stroke="{_utilisation_colour(u)}" stroke-width="{width_px}" data-utilisation="{u:.3f}"/>')
    for panel, x, y in sorted(lifts):
        px, py = frame.at(panel, x, y)
        body.append(f'<rect class="lift" x="{_fmt(px - 5)}" y="{_fmt(py - 5)}" width="10" height="10" '
                    f'fill="none" stroke="#333" stroke-width="1.5"><title>lift</title></rect>')
    # Routes: one path each (a subpath per run of legs on one level), arrows along it.
    marks: list[str] = []
    for r_index, route in enumerate(response.routes):
        # r_index only offsets routes a little, so several on one aisle stay visible
        c = colours[str(route.agv)]
        runs: list[list[tuple[float, float]]] = []
        for leg in route.legs:
            run: list[tuple[float, float]] = []
            previous = None
            for nid in leg.path or []:
                n = nodes.get(nid)
                if n is None:  # an AGV's position on an edge: the route is drawn from the edge's end
                    continue
                if run and level[n.z] != previous:  # a lift: the run goes on in another panel
                    if len(run) > 1:
                        runs.append(run)
                    run = []
                run.append(frame.at(level[n.z], n.x, n.y))
                previous = level[n.z]
            if len(run) > 1:
                runs.append(run)
        offset = (r_index % 5 - 2) * 1.2  # side by side where routes share an aisle
        d = " ".join("M" + " L".join(f"{_fmt(x + offset)},{_fmt(y + offset)}" for x, y in run)
                     for run in runs if len(run) > 1)
        body.append(f'<path class="route" data-agv="{escape(str(route.agv))}" d="{d}" fill="none" stroke="{c}" '
                    f'stroke-width="2.4" stroke-opacity="0.85" stroke-linejoin="round"/>')
        marks.extend(_arrows(runs, c, offset))
        for order, (stop, drop) in enumerate(_visits(route), start=1):
            n = nodes[deliver_to[stop] if drop else cargo_node[stop]]
            x, y = frame.at(level[n.z], n.x, n.y)
            marks.append(_stop_mark(x, y, c, order, drop))
    marks.extend(_terminals(request, nodes, frame, level))
    body.extend(marks)
    body.extend(_legend(response, width, height, colours))
    return _svg(width, height, response, body)


def _arrows(runs: list[list[tuple[float, float]]], colour: str, offset: float) -> list[str]:
    """An arrowhead halfway along each run long enough to carry one."""
    out = []
    for run in runs:
        lengths = [math.dist(a, b) for a, b in zip(run[:-1], run[1:])]
        total = sum(lengths)
        if total < 24:
            continue
        half, walked = total / 2, 0.0
        for (a, b), length in zip(zip(run[:-1], run[1:]), lengths):
            if walked + length >= half and length > 0:
                t = (half - walked) / length
                x, y = a[0] + t * (b[0] - a[0]) + offset, a[1] + t * (b[1] - a[1]) + offset
                angle = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
                out.append(f'<path class="direction" d="M-4,-3.5 L4,0 L-4,3.5 z" fill="{colour}" '
                           f'transform="translate({_fmt(x)},{_fmt(y)}) rotate({angle:.0f})"/>')
                break
            walked += length
    return out


def _terminals(request: PlanRequest, nodes: dict, frame: _Frame, level: dict) -> list[str]:
    out = []
    places: dict[object, str] = {}
    if request.depot is not None and not hasattr(request.depot, "x"):
        places[request.depot] = "depot"
    for agv in request.agvs or []:
        for where, word in ((agv.start, "start"), (agv.end, "end")):
            if where is not None and not hasattr(where, "x") and where not in places:
                places[where] = f"{word} of {agv.id}"
    for nid, label in sorted(places.items(), key=lambda kv: str(kv[0])):
        n = nodes[nid]
        x, y = frame.at(level[n.z], n.x, n.y)
        out.append(f'<rect class="depot" x="{_fmt(x - 7)}" y="{_fmt(y - 7)}" width="14" height="14" fill="#222"/>'
                   f'<text x="{_fmt(x + 10)}" y="{_fmt(y - 8)}" font-size="10">{escape(label)}</text>')
    return out


def _render_plane(request: PlanRequest, response: PlanResponse) -> str:
    """Stops at their coordinates (on a circle where a matrix gave none), tours as segments."""
    points: dict[object, tuple[float, float]] = {}
    placed = all(c.x is not None for c in request.cargo)
    n = len(request.cargo)
    for k, c in enumerate(request.cargo):
        points[c.id] = (c.x, c.y) if placed else (math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n))
    depot = request.depot if request.depot is not None and hasattr(request.depot, "x") else None
    points["depot"] = (depot.x, depot.y) if depot is not None and placed else (0.0, 0.0)
    for agv in request.agvs or []:
        for where, word in ((agv.start, "start"), (agv.end, "end")):
            if where is not None and hasattr(where, "x"):
                points[(agv.id, word)] = (where.x, where.y)
    frame = _Frame([p[0] for p in points.values()], [p[1] for p in points.values()], 1)
    colours = _colours(response)
    width = PANEL
    timeline, timeline_h = _timeline(request, response, LEGEND_H + frame.height, width, colours)
    height = LEGEND_H + frame.height + timeline_h + 20 + 16 * len(response.routes)
    body: list[str] = [*timeline]
    if not placed:
        body.append(f'<text x="{PAD}" y="{_fmt(LEGEND_H + 14)}" font-size="11" fill="#555">positions not given: '
                    f'stops on a circle</text>')
    drops = {c.id: (c.deliver_to.x, c.deliver_to.y) for c in request.cargo if hasattr(c.deliver_to, "x")}
    for route in response.routes:
        c = colours[str(route.agv)]
        first, last = route.legs[0].from_, route.legs[-1].to
        stops = [drops[stop] if drop else points[stop] for stop, drop in _visits(route)]
        seq = [points.get((route.agv, "start")) if first == "start" else points["depot"], *stops,
               points.get((route.agv, "end")) if last == "end" else points["depot"]]
        pixels = [frame.at(0, *p) for p in seq]
        d = "M" + " L".join(f"{_fmt(x)},{_fmt(y)}" for x, y in pixels)
        body.append(f'<path class="route" data-agv="{escape(str(route.agv))}" d="{d}" fill="none" stroke="{c}" '
                    f'stroke-width="2" stroke-linejoin="round"/>')
        body.extend(_arrows([[a, b] for a, b in zip(pixels[:-1], pixels[1:])], c, 0.0))
        for order, ((x, y), (_, drop)) in enumerate(zip(pixels[1:-1], _visits(route)), start=1):
            body.append(_stop_mark(x, y, c, order, drop))
    x, y = frame.at(0, *points["depot"])
    body.append(f'<rect class="depot" x="{_fmt(x - 7)}" y="{_fmt(y - 7)}" width="14" height="14" fill="#222"/>')
    body.extend(_legend(response, width, height, colours))
    return _svg(width, height, response, body)
