"""The convergence stop of default requests: how soon a search stops, at what gap vs LKH-3.

    python -m bench.convergence                              # the table of bench/RESULTS.md
    python -m bench.convergence --rules 6:0.35 4:0.35:85 --sets wh200 --instances 4

Per instance, LKH-3 (elkai, RUNS=1) on the cost matrix first; then, for every rule
"k:share[:stops]", the colony searches it as the planner does for a default request
(expert heuristic, no Lin-Kernighan chains, the default 2 s cap), once per solver seed.
The planner gives asymmetric costs (one-way sets) a rule of their own: compare the rules
per set.
A rule stops once the best cost has not improved for k iterations (or n / stops, if more:
service.planning.planner.converge_patience) and for that share of the time spent
(service.aco.NoImprovement). Reported per set and rule: median, 90th percentile and mean
search time, mean and worst gap, and how many searches ended above +0.1%.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from bench.quality import problems
from bench.references import lkh3
from service.aco import ColonyParams, MaxRuntime, MultipleCriteria, NoImprovement, solve
from service.config import Settings
from service.planning.planner import Planner, converge_patience
from service.runtime import warmup


def _rule(text: str) -> tuple[int, float, int | None]:
    k, share, *per = text.split(":")
    return int(k), float(share), int(per[0]) if per else None


def _label(rule: tuple[int, float, int | None]) -> str:
    k, share, per = rule
    return f"{f'max({k}, n/{per})' if per else k} it, {share:.0%}"


def search(cost, rule: tuple[int, float, int | None], seed: int, cap: float) -> tuple[float, float]:
    """(cost, seconds) of one default search under ``rule``."""
    k, share, per = rule
    n = cost.shape[0]
    patience = k if per is None else converge_patience(k, n, per)
    start = time.perf_counter()
    stop = MultipleCriteria([MaxRuntime(cap, start=start), NoImprovement(patience, share, start=start)])
    result = solve(cost, None, ColonyParams(lin_kernighan=False), stop, seed=seed)
    return result.cost, time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rules", nargs="+", default=["6:0.35", "4:0.35", "4:0.35:85"],
                    help="k:share[:stops], k iterations (at least; one more per that many stops) and a share")
    ap.add_argument("--sets", nargs="+", default=["wh100", "wh200", "wh500", "wh200-oneway"])
    ap.add_argument("--instances", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=2, help="solver seeds per instance")
    ap.add_argument("--seed", type=int, default=6000, help="first instance seed")
    args = ap.parse_args()
    rules = [_rule(r) for r in args.rules]
    cap = Settings().default_time_limit_ms / 1000
    warmup.prepare(Planner(Settings(warmup=False)))  # every kernel before any clock starts
    rows = []
    for name in args.sets:
        runs: dict[tuple[int, float, int | None], list[tuple[float, float]]] = {r: [] for r in rules}
        for label, problem in problems(name, args.instances, args.seed):
            _, ref, _ = lkh3(problem.cost)
            for rule in rules:
                for seed in range(args.seeds):
                    cost, seconds = search(problem.cost, rule, seed, cap)
                    runs[rule].append((cost / ref - 1.0, seconds))
            print(f"{label} n={problem.n}: " + ", ".join(
                f"{_label(r)} {100 * statistics.mean(g for g, _ in runs[r][-args.seeds:]):+.3f}%"
                for r in rules), flush=True)
        for rule, vals in runs.items():
            gaps, secs = [100 * g for g, _ in vals], [1000 * s for _, s in vals]
            p90 = statistics.quantiles(secs, n=10)[-1] if len(secs) > 1 else secs[0]
            rows.append(f"| {name} | {_label(rule)} | {statistics.median(secs):.0f} | {p90:.0f} | {statistics.mean(secs):.0f} | "
                        f"{statistics.mean(gaps):+.3f}% | {max(gaps):+.3f}% | {sum(g > 0.1 for g in gaps)} of {len(gaps)} |")
    print(f"\nmachine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; "
          f"{args.instances} instances per set (seeds {args.seed}-), {args.seeds} solver seeds each\n")
    print("| set | rule | search p50 ms | p90 ms | mean ms | gap vs LKH-3 mean | max | above +0.1% |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
