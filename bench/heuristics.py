"""Neural vs expert heuristic in the same colony, same seeds, same budget.

    python -m bench.heuristics                  # the table of bench/RESULTS.md
    python -m bench.heuristics --instances 2 --sets wh100 tsp200

Held-out instances (seeds no training run uses). Local search off: both heuristics
get the same iteration budget and ant count. Local search on: both get LKH-3's time
on that instance. Costs are reported as gaps vs LKH-3 on the same matrix.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from bench.quality import problems
from bench.references import lkh3
from service.aco import ColonyParams, MaxIterations, MaxRuntime, solve
from service.config import get_settings
from service.domain.cost import expert_heuristic
from service.store import ModelStore


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="+", default=["wh100", "wh200", "wh500", "tsp200", "tsp500"])
    ap.add_argument("--instances", type=int, default=4)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--ants", type=int, default=32)
    ap.add_argument("--seed", type=int, default=5000)
    args = ap.parse_args()
    cfg = get_settings()
    store = ModelStore(cfg.model_store, cfg.model_name, cfg.model_version)
    store.reload()
    model = store.default()
    if model is None:
        raise SystemExit(f"no model in {cfg.model_store}")
    print(f"model {model.ref.name}/{model.ref.version} ({model.ref.sha256[:12]}), beta {model.beta}")
    rows = []
    for name in args.sets:
        gaps = defaultdict(list)
        for label, p in problems(name, args.instances, args.seed):
            _, ref, t_ref = lkh3(p.cost)
            heuristics = {"expert": (lambda p=p: expert_heuristic(p.cost), ColonyParams.beta),
                          "neural": (lambda p=p: model.heuristic(p), model.beta)}
            line = [label]
            for heur, (make_eta, beta) in heuristics.items():
                off = ColonyParams(local_search=False, n_ants=args.ants, beta=beta)
                c_off = solve(p.cost, make_eta(), off, MaxIterations(args.iterations), seed=1).cost
                clock = MaxRuntime(t_ref)  # the heuristic's own time counts against the budget
                c_on = solve(p.cost, make_eta(), ColonyParams(beta=beta), clock, seed=1).cost
                gaps[f"{heur} no-LS"].append(c_off / ref - 1)
                gaps[f"{heur} +LS"].append(c_on / ref - 1)
                line.append(f"{heur}: {100 * (c_off / ref - 1):+.2f}% / {100 * (c_on / ref - 1):+.3f}%")
            print(" | ".join(line), flush=True)
        rows.append((name, {k: float(np.mean(v)) for k, v in gaps.items()}))
    print(f"\ninstances per set: {args.instances}, seed {args.seed}; no-LS: {args.ants} ants x "
          f"{args.iterations} iterations; +LS: LKH-3's time per instance\n")
    print("| set | expert, no LS | neural, no LS | expert + LS | neural + LS |\n|---|---|---|---|---|")
    for name, g in rows:
        print(f"| {name} | {100 * g['expert no-LS']:+.2f}% | {100 * g['neural no-LS']:+.2f}% | "
              f"{100 * g['expert +LS']:+.3f}% | {100 * g['neural +LS']:+.3f}% |")


if __name__ == "__main__":
    main()
