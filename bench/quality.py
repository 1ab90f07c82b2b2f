"""Quality at LKH-3's time: gap vs LKH-3 on the same cost matrix, in the same run.

    python -m bench.quality                       # the full table of bench/RESULTS.md
    python -m bench.quality --sets tsp200 wh100 --instances 2   # a quick look

For every instance: LKH-3 (elkai, RUNS=1) runs first and its wall time T becomes the
budget of every other solver on that instance. Gaps are (cost / LKH cost - 1).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.references import lkh3, ortools_gls
from service.aco import ColonyParams, MaxRuntime, solve, solve_ils
from service.config import Settings
from service.domain.cost import expert_heuristic
from service.domain.problem import Problem, build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.planning.planner import Planner
from service.runtime import warmup

ROOT = Path(__file__).resolve().parent.parent
PUBLIC = ROOT.parent / "shared" / "bench-data"

WAREHOUSES = {  # cargo -> warehouse shape (levels, aisles, slots)
    100: (4, 12, 30),
    200: (4, 16, 30),
    500: (4, 20, 40),
}


def problems(name: str, count: int, seed: int) -> Iterator[tuple[str, Problem]]:
    """Instances of a named set, as problems with their cost matrices."""
    if name.startswith("public-tsp"):
        coords = np.load(PUBLIC / f"tsp{name.removeprefix('public-tsp')}_test128.npz")["coords"]
        for k in range(min(count, len(coords))):
            yield f"{name}#{k}", build_problem(PlanRequest.model_validate(tsp_request(coords[k])))
    elif name.startswith("tsp"):
        n = int(name.removeprefix("tsp"))
        for k in range(count):
            yield f"{name}#{k}", build_problem(PlanRequest.model_validate(tsp_request(tsp_coords(n, seed + k))))
    elif name.startswith("wh"):
        one_way = name.endswith("-oneway")
        n = int(name.removeprefix("wh").removesuffix("-oneway"))
        levels, aisles, slots = WAREHOUSES[n]
        for k in range(count):
            body = warehouse_request(n, seed + k, levels=levels, aisles=aisles, slots=slots, one_way=one_way)
            yield f"{name}#{k}", build_problem(PlanRequest.model_validate(body))
    else:
        raise ValueError(f"unknown instance set {name!r}")


@dataclass
class Row:
    set: str
    solver: str
    cost: float
    gap: float
    seconds: float
    ratio: float


Solver = Callable[[Problem, float, int], float]


def _expert(problem: Problem) -> np.ndarray:
    return expert_heuristic(problem.cost)


def solvers(names: list[str]) -> dict[str, Solver]:
    table: dict[str, Solver] = {
        "ortools-gls": lambda p, t, s: ortools_gls(p.cost, t)[1],
        "aco": lambda p, t, s: solve(p.cost, _expert(p), ColonyParams(local_search=False, n_ants=64),
                                     MaxRuntime(t), seed=s).cost,
        "ils": lambda p, t, s: solve_ils(p.cost, MaxRuntime(t), seed=s).cost,
        "nahaco-expert": lambda p, t, s: solve(p.cost, _expert(p), ColonyParams(), MaxRuntime(t), seed=s).cost,
    }
    if "nahaco-neural" in names:
        from service.config import get_settings
        from service.store import ModelStore

        cfg = get_settings()
        store = ModelStore(cfg.model_store, cfg.model_name, cfg.model_version)
        store.reload()
        model = store.default()
        if model is None:
            raise SystemExit("nahaco-neural needs a model in the store")
        def neural(p: Problem, t: float, s: int) -> float:
            clock = MaxRuntime(t)  # started before inference: the network's time counts
            return solve(p.cost, model.heuristic(p), ColonyParams(beta=model.beta), clock, seed=s).cost

        table["nahaco-neural"] = neural
    return {k: table[k] for k in names}


def run(sets: list[str], names: list[str], count: int, seed: int) -> list[Row]:
    chosen = solvers(names)
    rows = []
    for name in sets:
        per: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
        for label, problem in problems(name, count, seed):
            _, ref, t_ref = lkh3(problem.cost)
            per["lkh3"].append((ref, 0.0, t_ref))
            line = [f"{label} n={problem.n} lkh3 {ref:.4f} ({t_ref:.2f}s)"]
            for solver, fn in chosen.items():
                t = time.perf_counter()
                cost = fn(problem, t_ref, seed)
                elapsed = time.perf_counter() - t
                per[solver].append((cost, cost / ref - 1.0, elapsed / t_ref))
                line.append(f"{solver} {100 * (cost / ref - 1):+.2f}%")
            print(" | ".join(line), flush=True)
        t_ref_mean = float(np.mean([x[2] for x in per["lkh3"]]))
        for solver, vals in per.items():
            a = np.array(vals)
            secs = t_ref_mean if solver == "lkh3" else float(np.mean(a[:, 2])) * t_ref_mean
            rows.append(Row(name, solver, float(a[:, 0].mean()), float(a[:, 1].mean()), secs,
                            1.0 if solver == "lkh3" else float(np.mean(a[:, 2]))))
    return rows


def table(rows: list[Row]) -> str:
    out = ["| set | solver | mean cost | gap vs LKH-3 | time/instance (s) | time / LKH time |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.set} | {r.solver} | {r.cost:.4f} | {100 * r.gap:+.3f}% | {r.seconds:.2f} | {r.ratio:.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="+", default=["public-tsp500", "public-tsp1000", "wh100", "wh200", "wh500",
                                                  "wh100-oneway", "wh200-oneway", "wh500-oneway"])
    ap.add_argument("--solvers", nargs="+", default=["ils", "nahaco-expert"])
    ap.add_argument("--instances", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args()
    # Compile every kernel before any clock starts (a short timed run compiles only what it
    # reaches), the ILS baseline's on top, then freeze the heap as the service does.
    warmup.compile_kernels(Planner(Settings(warmup=False)))
    for _, p in problems("tsp100", 1, 0):
        solve(p.cost, _expert(p), ColonyParams(), MaxRuntime(0.05), seed=0)
        solve(p.cost + np.triu(np.ones_like(p.cost)), _expert(p), ColonyParams(), MaxRuntime(0.05), seed=0)
        solve_ils(p.cost, MaxRuntime(0.05))
    warmup.freeze_heap()
    rows = run(args.sets, args.solvers, args.instances, args.seed)
    print(f"\nmachine: {platform.processor() or platform.machine()}, {platform.python_version()}; "
          f"instances per set: {args.instances}; seed {args.seed}\n")
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps([r.__dict__ for r in rows], indent=2))


if __name__ == "__main__":
    main()
