"""How fast the fleet annealing steps: ruin-and-recreate steps a second of a static search.

    python -m bench.steps                  # the instances of bench/RESULTS.md, 2 s each
    python -m bench.steps --seconds 5 --runs 3

Each instance's fleet problem on its static leg costs (no congestion phases, no
re-routing; Solomon's and the pallets' with their windows, the pallets' as transport
orders), searched by ``solve_fleet`` with the default settings for ``--seconds``; the
steps it took (the ants' share of the time included) over the wall time, best of
``--runs``. The machine's speed moves between runs (a host that takes some of the CPUs'
time), so compare two versions run by turns on the same machine, not against a table.
"""

from __future__ import annotations

import argparse

from bench.families import family_request, transport_request
from bench.fleet import cvrp_request, read_cvrp
from bench.windows import read_solomon
from bench.windows import request as solomon_request
from service.aco.fleet import FleetParams, solve_fleet
from service.aco.stop import MaxRuntime, MultipleCriteria
from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.fleet import fleet_data
from service.planning.planner import Planner
from service.planning.underway import underway
from service.runtime import warmup

INSTANCES = {
    "fleet 100 cargo / 8 AGVs": lambda: fleet_request(100, 8, 11),
    "X-n219-k73": lambda: cvrp_request(read_cvrp("X-n219-k73"), 1.0, 1),
    "X-n411-k19": lambda: cvrp_request(read_cvrp("X-n411-k19"), 1.0, 1),
    "sparse-k8 (seed 9)": lambda: family_request("sparse-k8", 9),
    "tight-k30 (seed 9)": lambda: family_request("tight-k30", 9),
    # Timed and paired searches: windows checked at every position, orders inserted whole.
    "Solomon R101": lambda: solomon_request(read_solomon("R101"), 1.0, 1),
    "Solomon RC208": lambda: solomon_request(read_solomon("RC208"), 1.0, 1),
    "pallets-k16 (seed 9)": lambda: transport_request("pallets-k16", 9),
}


class _Steps:
    """Counts the work the search reports; never stops it."""

    def __init__(self) -> None:
        self.done = 0

    def __call__(self, best_cost: float) -> bool:
        return False

    def add_work(self, steps: int) -> None:
        self.done += steps


def steps_per_second(body: dict, seconds: float) -> float:
    request = PlanRequest.model_validate(body)
    problem = build_problem(request)
    data, _ = fleet_data(problem, request, underway(problem, request))
    steps = _Steps()
    solve_fleet(data, None, FleetParams(), MultipleCriteria([MaxRuntime(seconds), steps]), seed=1)
    return steps.done / seconds


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--runs", type=int, default=2)
    args = p.parse_args(argv)
    warmup.prepare(Planner(Settings(warmup=False)))  # every kernel before any clock starts
    print(f"\nRuin-and-recreate steps a second, static fleet search of {args.seconds:g} s, best of {args.runs}\n")
    print("| instance | steps / s |")
    print("|---|---|")
    for name, make in INSTANCES.items():
        body = make()
        best = max(steps_per_second(body, args.seconds) for _ in range(args.runs))
        print(f"| {name} | {best / 1000:.1f}k |", flush=True)


if __name__ == "__main__":
    main()
