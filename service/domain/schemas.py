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


class Cargo(_Strict):
    id: NodeId
    node: NodeId | None = Field(None, description="Graph node holding the cargo (graph metric)")
    x: Finite | None = None
    y: Finite | None = None
    z: Finite | None = None
    size: NonNegative = 0.0
    weight: NonNegative = 0.0
    special: Positive = Field(1.0, description="Special-handling factor sc (Eq. 7); > 0")

    @model_validator(mode="after")
    def _has_position(self) -> Cargo:
        if self.node is None and (self.x is None or self.y is None):
            raise ValueError("cargo needs either 'node' or coordinates 'x', 'y' (and optional 'z')")
        if self.node is not None and any(v is not None for v in (self.x, self.y, self.z)):
            raise ValueError("give either 'node' or coordinates, not both")
        return self


class CostModel(_Strict):
    """Weights of Eq. 7 and Eq. 10; see DESIGN.md, cost model."""

    alpha: NonNegative = Field(0.5, description="Weight of size in Eq. 7")
    beta: NonNegative = Field(0.05, description="Weight of weight in Eq. 7")
    gamma: Positive = Field(1.0, description="Scale of the special factor in Eq. 7")
    delta: NonNegative = Field(0.5, description="Congestion adjustment of Eq. 10")
    default_capacity: Positive = Field(20.0, description="Edge capacity where none is given")
    speed: Positive = Field(1.0, description="Free-flow speed: t_e = length / speed")


class SolverOptions(_Strict):
    heuristic: Literal["neural", "expert"] = "expert"
    model_version: int | None = Field(None, ge=1)
    ants: int | None = Field(None, ge=1)
    iterations: int | None = Field(None, ge=1)
    time_limit_ms: int | None = Field(None, ge=1)
    seed: int | None = Field(None, ge=0, le=2**32 - 1)
    local_search: bool = True


class PlanRequest(_Strict):
    warehouse: Warehouse | None = None
    depot: NodeId | Point
    metric: Literal["graph", "manhattan", "euclidean"] | None = None
    cargo: list[Cargo] = Field(min_length=1)
    cost_model: CostModel = Field(default_factory=CostModel)
    solver: SolverOptions = Field(default_factory=SolverOptions)


# ---------------------------------------------------------------- response


class LegEdge(BaseModel):
    """One warehouse edge traversed by a leg, with its share of the figures."""

    source: NodeId
    target: NodeId
    edge: int = Field(description="Index into warehouse.edges")
    length: float
    free_flow_time: float
    congestion: float


class Leg(BaseModel):
    from_: NodeId = Field(alias="from", serialization_alias="from")
    to: NodeId
    path: list[NodeId] | None
    edges: list[LegEdge] | None
    distance: float
    handling: float
    congestion: float
    cost: float

    model_config = ConfigDict(populate_by_name=True)


class Route(BaseModel):
    agv: int
    stops: list[NodeId]
    legs: list[Leg]
    distance: float
    congestion: float
    cost: float


class Totals(BaseModel):
    distance: float
    congestion: float
    cost: float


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
    stopped_by: Literal["time_limit", "iterations", "exact"] = Field(
        description="what ended the search: the time limit, the iteration cap, or nothing "
        "(exact: three stops or fewer are enumerated, the tour is optimal)"
    )


class PlanResponse(BaseModel):
    plan_id: str
    model: ModelRef | None
    routes: list[Route]
    totals: Totals
    solver: SolverReport
