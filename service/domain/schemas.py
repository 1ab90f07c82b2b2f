"""Request and response models of the v1 HTTP contract (DESIGN.md).

Pydantic checks shapes, types and ranges here; cross-references (node ids, reachability)
are checked where the problem is built, in :mod:`service.domain.problem`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, StrictStr, model_validator

NodeId = StrictStr | StrictInt
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
# A time of day or a duration: bounded, so a route's sums of them stay exact in float64.
Time = Annotated[float, Field(ge=0, le=1e12, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Node(_Strict):
    id: NodeId
    x: Finite
    y: Finite
    z: Finite = 0.0


class Edge(_Strict):
    source: NodeId
    target: NodeId
    length: NonNegative | None = Field(None, description="Default: Manhattan distance of the end nodes (Eq. 8)")
    capacity: Positive | None = Field(None, description="Default: cost_model.default_capacity")
    traffic: NonNegative | None = Field(None, description="Current traffic tc_e; default 0")
    free_flow_time: NonNegative | None = Field(None, description="Default: length / cost_model.speed")
    directed: bool = Field(False, description="One-way edge source -> target")


class Warehouse(_Strict):
    nodes: list[Node] = Field(min_length=1)
    edges: list[Edge] = Field(default_factory=list)


class Point(_Strict):
    x: Finite
    y: Finite
    z: Finite = 0.0


class Window(_Strict):
    """When service may start (waiting for ``ready`` is allowed), in the plan's time units."""

    ready: Time = Field(0.0, description="Earliest start of service")
    due: Time | None = Field(None, description="Latest start of service; none: no limit")

    @model_validator(mode="after")
    def _ordered(self) -> Window:
        if self.due is not None and self.ready > self.due:
            raise ValueError(f"ready ({self.ready:g}) is after due ({self.due:g})")
        return self


class Shift(_Strict):
    """When an AGV works: it leaves its start no earlier than ``start`` and is back at its
    end no later than ``end``."""

    start: Time = 0.0
    end: Time | None = Field(None, description="None: no limit")

    @model_validator(mode="after")
    def _ordered(self) -> Shift:
        if self.end is not None and self.start > self.end:
            raise ValueError(f"start ({self.start:g}) is after end ({self.end:g})")
        return self


class Cargo(_Strict):
    id: NodeId
    node: NodeId | None = Field(
        None, description="Graph node holding the cargo (graph metric); or give x, y (and z)"
    )
    x: Finite | None = None
    y: Finite | None = None
    z: Finite | None = None
    size: NonNegative = 0.0
    weight: NonNegative = 0.0
    special: Positive = Field(1.0, description="Special-handling factor sc (Eq. 7); > 0")
    priority: Positive = Field(
        1.0, description="When the fleet cannot carry everything, the plan serves the most total "
        "priority first: lower priority stays behind first"
    )
    service_time: Time | None = Field(
        None, description="Time spent serving it (default cost_model.service_time); given, the plan has a "
        "clock: each route's visits say when its AGV arrives, serves and leaves"
    )
    window: Window | None = Field(None, description="When its service must start (hard: a cargo no AGV can "
                                  "serve inside it is unassigned, reason time_window); gives the plan a clock")
    deliver_to: NodeId | Point | None = Field(
        None, description="Makes the cargo a transport order: picked where it is, dropped here (a node id; a point "
        "without a graph) later on the same route. Its AGV's capacity then holds for the load on board at every "
        "moment. Gives the plan a clock (visits say what is picked, dropped and on board)")
    deliver_window: Window | None = Field(None, description="When the drop's service must start (with deliver_to)")
    deliver_service_time: Time | None = Field(None, description="Time the drop takes (with deliver_to; default "
                                              "cost_model.service_time)")

    @model_validator(mode="after")
    def _one_position(self) -> Cargo:
        if self.node is not None and any(v is not None for v in (self.x, self.y, self.z)):
            raise ValueError("give either 'node' or coordinates, not both")
        if (self.x is None) != (self.y is None):
            raise ValueError("coordinates need both 'x' and 'y'")
        if self.deliver_to is None and (self.deliver_window is not None or self.deliver_service_time is not None):
            raise ValueError("deliver_window and deliver_service_time describe a drop: give deliver_to")
        return self


class EdgePosition(_Strict):
    """A point on a warehouse edge, driving towards ``edge[1]``."""

    edge: tuple[NodeId, NodeId] = Field(description="[source, target]: the edge it is on, in the direction it "
                                        "drives (a one-way edge only its own way)")
    offset: NonNegative = Field(description="Length already driven from the source (at most the edge's length)")


class Capacity(_Strict):
    """What one AGV carries at most; a missing dimension is unlimited."""

    weight: NonNegative | None = Field(None, description="Sum of the weight of the cargo on board")
    size: NonNegative | None = Field(None, description="Sum of the size of the cargo on board")
    items: int | None = Field(None, ge=0, description="Number of cargo on board")


class Agv(_Strict):
    id: NodeId
    start: NodeId | Point | None = Field(
        None, description="Node id (a point without a graph) where the AGV starts; default the depot"
    )
    end: NodeId | Point | None = Field(None, description="Where it ends; default its start")
    capacity: Capacity = Field(default_factory=Capacity)
    max_distance: Positive | None = Field(None, description="Longest route it may drive (sum of leg distances)")
    shift: Shift | None = Field(None, description="When it works (its route starts at shift.start); gives the "
                                "plan a clock")
    speed: Positive = Field(1.0, ge=1e-6, le=1e6, description="Its speed as a factor of the free-flow speed: each of its legs "
                            "takes travel time / speed (the congestion delay included)")
    position: NodeId | EdgePosition | None = Field(
        None, description="Where it is now (an AGV under way), instead of start: a node id, or a point on an edge "
        "that its route first finishes; its first leg then starts at a node named '<agv id>@position', and its "
        "end defaults to the edge's target")
    available_at: Time | None = Field(None, description="When it is at its start (an AGV under way: when it "
                                      "gets there); its route starts then, or at its shift's start if later. "
                                      "Gives the plan a clock")
    on_board: list[NodeId] = Field(default_factory=list, description="Ids of request cargo it already carries: "
                                   "in its load from the start, not visited again, brought to its end; a transport "
                                   "order (deliver_to) on board is dropped on its route, its one stop")
    committed: list[NodeId] = Field(default_factory=list, description="Ids of request cargo it has been told to "
                                    "serve next, in that order: the plan keeps them first on its route and only "
                                    "adds stops after them. A transport order's id is its pick, or its drop where "
                                    "the AGV already has it (on board or picked earlier here)")


    @model_validator(mode="after")
    def _one_start(self) -> Agv:
        if self.position is not None and self.start is not None:
            raise ValueError("give start or position (where an AGV under way is now), not both")
        return self

    @model_validator(mode="after")
    def _available_in_shift(self) -> Agv:
        end = self.shift.end if self.shift is not None else None
        if self.available_at is not None and end is not None and self.available_at > end:
            raise ValueError(f"available_at ({self.available_at:g}) is after its shift's end ({end:g})")
        return self


class MatrixInput(_Strict):
    """Leg figures given directly, over the depot then the cargo in request order."""

    distance: list[list[NonNegative]] = Field(description="d_ij; the diagonal is ignored")
    congestion: list[list[NonNegative]] | None = Field(None, description="con_ij, default 0")
    duration: list[list[NonNegative]] | None = Field(
        None, description="Travel times t_ij (default d_ij / cost_model.speed); given, the plan has a clock")


class CostModel(_Strict):
    """Weights of Eq. 7 and Eq. 10; see DESIGN.md, cost model."""

    alpha: NonNegative = Field(0.5, description="Weight of size in Eq. 7")
    beta: NonNegative = Field(0.05, description="Weight of weight in Eq. 7")
    gamma: Positive = Field(1.0, description="Scale of the special factor in Eq. 7")
    delta: NonNegative = Field(0.5, description="Congestion adjustment of Eq. 10")
    default_capacity: Positive = Field(20.0, description="Edge capacity where none is given")
    speed: Positive = Field(1.0, description="Free-flow speed: t_e = length / speed")
    agv_traffic: NonNegative = Field(
        1.0, description="kappa: traffic one traversal of an edge by another planned route adds "
        "(DESIGN.md, congestion between routes); 0 plans each route on the request's traffic alone"
    )
    service_time: Time = Field(
        0.0, description="Service time of cargo without their own; given, the plan has a clock"
    )
    lateness: NonNegative = Field(
        0.0, description="Soft time windows: cost per unit of time a service (a pick, or a transport order's "
        "drop) starts after its window's due, times the cargo's priority; 0 makes windows hard (a stop is never "
        "planned late). Shifts stay hard"
    )
    change_penalty: NonNegative = Field(
        0.0, description="With a baseline: cost per cargo stop the plan moves to another AGV than the "
        "baseline's or leaves unassigned for other cargo, and half of it per stop it serves out of the "
        "baseline's order on the same AGV (the response's changes: moved, unassigned, reordered). The search "
        "weighs it against the plan's cost, never against serving one more cargo; reported in changes.penalty, "
        "not in the routes' costs. 0: no stop is held to the baseline"
    )


class SolverOptions(_Strict):
    heuristic: Literal["auto", "neural", "expert"] = Field(
        "auto", description="expert: Eq. 7 (1 / leg cost); neural: the served model's network (503 without one); "
        "auto: the network where it measurably beats Eq. 7, a single route with local_search false, else Eq. 7 "
        "(README, 'Which heuristic'). The response's solver.heuristic names the one used"
    )
    model_version: int | None = Field(None, ge=1, description="The model version a neural plan uses "
                                      "(default: the store's default)")
    ants: int | None = Field(None, ge=1)
    iterations: int | None = Field(None, ge=1)
    time_limit_ms: int | None = Field(None, ge=1)
    seed: int | None = Field(None, ge=0, le=2**32 - 1)
    local_search: bool = True
    stop_when_converged: bool = Field(
        True, description="Stop once the best plan has stopped improving (stopped_by 'converged'); false "
        "searches until the time limit, with deeper local search (Lin-Kernighan chains) that pays over "
        "a long search. A request bounded by iterations alone always runs them all, with the deeper moves."
    )


class BaselineRoute(_Strict):
    agv: NodeId
    stops: list[NodeId] = Field(description="Cargo ids in the order the AGV was to serve them")


class Baseline(_Strict):
    """The plan the AGVs are executing: the search starts from it, and the answer counts
    what changed. Its routes, or the id of a plan the service kept."""

    routes: list[BaselineRoute] | None = None
    plan_id: str | None = Field(None, description="A plan this service made (kept NAHACO_PLAN_RETENTION_S), or "
                                "a plan job's id")

    @model_validator(mode="after")
    def _one(self) -> Baseline:
        if (self.routes is None) == (self.plan_id is None):
            raise ValueError("a baseline gives either its routes or the plan_id of a kept plan")
        return self


class PlanRequest(_Strict):
    warehouse: Warehouse | None = None
    depot: NodeId | Point | None = Field(None, description="Node id, or a point without a graph; "
                                         "optional with the matrix metric")
    metric: Literal["graph", "manhattan", "euclidean", "matrix"] | None = Field(
        None, description="Default: graph with a warehouse, matrix with a matrix, else euclidean"
    )
    matrix: MatrixInput | None = None
    cargo: list[Cargo] = Field(min_length=1)
    agvs: list[Agv] | None = Field(
        None, min_length=1, description="The fleet; without it one AGV with no capacity limit plans "
        "from the depot (route agv 0)"
    )
    cost_model: CostModel = Field(default_factory=CostModel)
    solver: SolverOptions = Field(default_factory=SolverOptions)
    baseline: Baseline | None = Field(None, description="The plan the AGVs are executing (with agvs): a warm "
                                      "start, and the response's changes count against it")

    @property
    def has_clock(self) -> bool:
        """Whether the plan reports times: a service time, or travel times, are given
        (DESIGN.md, time)."""
        return ("service_time" in self.cost_model.model_fields_set
                or any(c.service_time is not None for c in self.cargo)
                or (self.matrix is not None and self.matrix.duration is not None)
                or self.timed or self.transport or any(a.available_at is not None for a in self.agvs or []))

    @property
    def timed(self) -> bool:
        """Whether times constrain the plan: a cargo's window or an AGV's shift."""
        return any(c.window is not None or c.deliver_window is not None for c in self.cargo) or any(
            a.shift is not None for a in self.agvs or [])

    @property
    def transport(self) -> bool:
        """Whether some cargo is a transport order (``deliver_to``)."""
        return any(c.deliver_to is not None for c in self.cargo)


# ---------------------------------------------------------------- response


class LegEdge(BaseModel):
    """One warehouse edge traversed by a leg, with its share of the figures."""

    source: NodeId
    target: NodeId
    edge: int = Field(description="Index into warehouse.edges")
    length: float
    free_flow_time: float
    traffic: float = Field(description="Traffic met: the edge's own plus agv_traffic x the other "
                           "routes' traversals of it")
    congestion: float = Field(description="free_flow_time * delta * traffic / capacity (Eq. 10)")


class Leg(BaseModel):
    from_: NodeId = Field(alias="from", serialization_alias="from")
    to: NodeId
    path: list[NodeId] | None
    edges: list[LegEdge] | None
    distance: float
    handling: float
    congestion: float
    induced_congestion: float = Field(description="The part of congestion the other routes cause")
    cost: float

    model_config = ConfigDict(populate_by_name=True)


class Load(BaseModel):
    weight: float
    size: float
    items: int


def _absent(value: object) -> bool:
    return value is None


class Visit(BaseModel):
    """One stop of a route on the plan's clock (time units of the request's free-flow times)."""

    cargo: NodeId
    kind: Literal["pick", "drop"] = Field("pick", description="pick: the cargo is loaded (every cargo's first "
                                          "visit); drop: a transport order's cargo is unloaded at its deliver_to")
    arrival: float = Field(description="When the AGV arrives: the previous departure plus the leg's travel "
                           "time (free-flow times plus the congestion delay of the request's traffic)")
    wait: float = Field(description="Time waiting before service starts (none without time windows)")
    start: float
    departure: float = Field(description="start + service_time")
    expected_delay: float = Field(description="Delay the other planned routes are expected to add by here "
                                  "(the route's induced congestion so far), not in arrival")
    late: float = Field(description="How late service starts (none without time windows)")
    load: Load = Field(description="On board after the visit")


class Route(BaseModel):
    agv: NodeId = Field(description="The AGV's id (0 for a request without agvs)")
    stops: list[NodeId] = Field(description="Cargo ids in visiting order; a transport order's id appears twice, "
                                "its pick then its drop")
    legs: list[Leg]
    load: Load = Field(description="All it carries over the route (each cargo once); with transport orders the "
                       "most on board at once is in its visits")
    distance: float
    congestion: float
    induced_congestion: float
    cost: float = Field(description="The legs' cost, plus late_cost with soft windows")
    late_cost: float | None = Field(None, exclude_if=_absent, description="With soft windows "
                                    "(cost_model.lateness > 0): lateness x priority x each visit's late; absent "
                                    "otherwise")
    on_board: list[NodeId] | None = Field(None, exclude_if=_absent, description="Cargo it carried from the start "
                                          "(agvs[].on_board), in its load; absent when none")
    visits: list[Visit] | None = Field(None, exclude_if=_absent, description="With a clock (a service_time "
                                       "given): the stops in order, with their times; absent otherwise")
    start_time: float | None = Field(None, exclude_if=_absent, description="With a clock: when the AGV leaves")
    end_time: float | None = Field(None, exclude_if=_absent, description="With a clock: when it is at its end")


class Unassigned(BaseModel):
    id: NodeId
    reason: Literal["exceeds_capacity", "unreachable", "fleet_capacity", "max_distance", "time_window",
                    "shift"] = Field(
        description="exceeds_capacity: heavier or larger than every AGV carries; unreachable: no AGV "
        "that can carry it can reach it and get back; max_distance: every such AGV would drive too "
        "far; time_window: no such AGV reaches it before its window's due; shift: none that does gets back "
        "to its end before its shift ends; fleet_capacity: the fleet is full (capacity, distance or time: "
        "lower priority stays behind first)"
    )
    message: str


class Totals(BaseModel):
    distance: float
    congestion: float
    induced_congestion: float
    cost: float
    max_utilisation: float | None = Field(
        description="Largest (traffic + agv_traffic x traversals) / capacity over the edges the plan "
        "drives; null without a graph"
    )
    agvs_used: int
    makespan: float | None = Field(None, exclude_if=_absent, description="With a clock: the latest end_time")
    wait: float | None = Field(None, exclude_if=_absent, description="With a clock: all routes' waiting")
    lateness: float | None = Field(None, exclude_if=_absent, description="With a clock: all visits' lateness")
    late_cost: float | None = Field(None, exclude_if=_absent, description="With soft windows: all routes' "
                                    "late_cost (in cost)")


class ModelRef(BaseModel):
    name: str
    version: int
    sha256: str


class SolverReport(BaseModel):
    heuristic: str
    iterations: int
    elapsed_ms: float
    ants: int
    seed: int
    local_search: bool
    time_limit_ms: int | None
    stopped_by: Literal["time_limit", "iterations", "converged", "exact", "cancelled", "running"] = Field(
        description="what ended the search: the time limit, the iteration cap, convergence (the best "
        "plan stopped improving), a cancelled job, or nothing (exact: three stops or fewer are enumerated, "
        "the tour is optimal); 'running' on the best plan so far of a job still searching"
    )
    warnings: list[str] = Field(default_factory=list, description="What the time limit cut short, e.g. a "
                                "plan that is only the greedy tour because the limit left no room to search")


class KeptRoute(BaseModel):
    agv: NodeId
    stops: list[NodeId]


class KeptPlan(BaseModel):
    """A plan as the service keeps it: enough to be a baseline, and its totals."""

    plan_id: str
    routes: list[KeptRoute]
    totals: Totals


class Changes(BaseModel):
    """The plan against the request's baseline, per cargo stop."""

    kept: int = Field(description="On the same AGV, in a longest run of its stops kept in the baseline's order")
    moved: int = Field(description="On another AGV")
    reordered: int = Field(description="On the same AGV, outside a longest run of its stops kept in the "
                           "baseline's order: the fewest stops that, moved, give the new order")
    new: int = Field(description="Not in the baseline")
    dropped: int = Field(description="In the baseline, not on a route now (unassigned, on board, or gone)")
    unassigned: int = Field(0, description="Of the dropped, those the plan leaves unassigned for fleet_capacity "
                            "(it could serve them, and serves others): moved off their AGV")
    penalty: float = Field(0.0, description="cost_model.change_penalty x (moved + unassigned + reordered / 2)")


class PlanResponse(BaseModel):
    plan_id: str
    model: ModelRef | None
    routes: list[Route] = Field(description="One per AGV that moves")
    unassigned: list[Unassigned] = Field(default_factory=list)
    totals: Totals
    solver: SolverReport
    changes: Changes | None = Field(None, exclude_if=_absent, description="With a baseline: what changed")


# ---------------------------------------------------------------- errors


class ErrorDetail(BaseModel):
    field: str | None
    message: str
    type: str


class ErrorBody(BaseModel):
    code: str = Field(description="Machine-readable reason, e.g. unknown_node, overloaded, deadline_exceeded")
    message: str
    field: str | None = Field(description="The offending field, e.g. cargo[3].node; null where none is to blame")
    details: list[ErrorDetail] | None = Field(None, description="Every validation error (validation_error only)")
    retry_after: int | None = Field(None, description="Seconds until a retry is likely admitted (503 overloaded, "
                                    "also in the Retry-After header)")


class ErrorResponse(BaseModel):
    """Every 4xx and 5xx body."""

    error: ErrorBody


# ---------------------------------------------------------------- plan jobs


class Callback(_Strict):
    url: str = Field(pattern=r"^https?://", description="Where the finished job is POSTed (Standard Webhooks)")
    secret: str | None = Field(
        None, description="Standard Webhooks secret, whsec_ + base64; default the service's NAHACO_WEBHOOK_SECRET"
    )


class PlanJobRequest(PlanRequest):
    """A plan request, planned asynchronously; optionally POSTed back when done."""

    callback: Callback | None = None


class JobProgress(BaseModel):
    elapsed_ms: float
    iterations: int
    best_cost: float | None


class WebhookState(BaseModel):
    url: str
    id: str | None = Field(None, description="The webhook-id every attempt carries")
    attempts: int
    delivered: bool
    given_up: bool = Field(False, description="No more attempts will be made")
    last_status: int | None = Field(description="HTTP status of the last answer, null if none came")
    last_error: str | None = Field(description="Why the last attempt failed: the kind of transport error, or why "
                                   "the destination was refused; never the receiver's answer")


JobStatus = Literal["queued", "waiting", "running", "succeeded", "failed", "cancelled"]


class JobAccepted(BaseModel):
    id: str
    status: JobStatus


class PlanJob(BaseModel):
    """A plan job: its state, its best plan so far (while running) or final plan, its error."""

    id: str
    status: JobStatus = Field(description="queued; waiting (a worker holds it, for a planning thread); running; "
                              "then succeeded, failed or cancelled")
    created: str = Field(description="ISO 8601, UTC")
    started: str | None
    finished: str | None
    progress: JobProgress | None
    result: PlanResponse | None = Field(description="The best plan so far while running; the plan when done "
                                        "(also when cancelled: the best plan found)")
    error: ErrorBody | None
    webhook: WebhookState | None
