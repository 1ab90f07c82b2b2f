"""Neural vs expert heuristic in the same colony, same seeds, same budget.

    python -m bench.heuristics --seed 5000 7000 9000 --csv runs.csv   # bench/RESULTS.md
    python -m bench.heuristics --from-csv bench/figures/heuristics-runs.csv
    python -m bench.heuristics --instances 2 --seeds 1 --sets wh100 tsp200   # a quick look

Held-out instances (seeds no training run uses). Every instance is planned with each
heuristic under every colony seed, in these regimes:

- local search off: the same iteration budget and ant count for both;
- local search on: a fraction of LKH-3's wall time on that instance (``--fractions``)
  or a fixed wall budget (``--budgets-ms``), the clock started before the heuristic is
  computed, so inference counts.

Gaps are vs LKH-3 on the same matrix. With local search on, one run's gap moves by
0.04 points on average from colony seed to colony seed (up to a quarter of a point),
so a comparison of a few single runs says little: the summary pairs the two
heuristics per instance (mean over seeds) and gives the mean difference with its
95% confidence interval.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy import stats

from bench.quality import problems
from bench.references import lkh3
from service.aco import ColonyParams, MaxIterations, MaxRuntime, solve
from service.aco.colony import candidate_lists
from service.aco.construct import nearest_neighbour
from service.config import Settings, get_settings
from service.domain.cost import expert_heuristic, tour_cost
from service.domain.problem import Problem
from service.model.threads import single_threaded_kernels
from service.planning.planner import Planner
from service.runtime import warmup
from service.store import LoadedModel, ModelStore

Heuristic = tuple[Callable[[Problem], np.ndarray], float]  # (eta of a problem, beta)


def load_model() -> LoadedModel:
    cfg = get_settings()
    store = ModelStore(cfg.model_store, cfg.model_name, cfg.model_version)
    store.reload()
    single_threaded_kernels()  # as the service runs the network
    model = store.default()
    if model is None:
        raise SystemExit(f"no model in {cfg.model_store}")
    return model


def warm_up(heuristics: dict[str, Heuristic]) -> None:
    """Compile every kernel and run the network once before any clock starts, then freeze
    the heap as the service does."""
    warmup.compile_kernels(Planner(Settings(warmup=False)))
    for _, p in problems("wh100", 1, 0):
        for make_eta, beta in heuristics.values():
            solve(p.cost, make_eta(p), ColonyParams(beta=beta), MaxRuntime(0.05), seed=0)
    warmup.freeze_heap()


def plan_instance(p: Problem, t_ref: float, heuristics: dict[str, Heuristic], regimes: list[str],
                  args: argparse.Namespace) -> dict[tuple[str, str], list[float]]:
    """Costs per (heuristic, regime), one per colony seed."""
    out: dict[tuple[str, str], list[float]] = defaultdict(list)
    if "no-LS" in regimes:  # the nearest-neighbour tour by cost, as a colony without local search starts
        greedy = nearest_neighbour(p.cost, candidate_lists(p.cost, ColonyParams.candidates, largest=False))
        out["greedy", "no-LS"] = [tour_cost(greedy, p.cost)] * args.seeds
    for seed in range(1, args.seeds + 1):
        for heur, (make_eta, beta) in heuristics.items():
            for regime in regimes:
                if regime == "no-LS":
                    params = ColonyParams(local_search=False, n_ants=args.ants, beta=beta)
                    cost = solve(p.cost, make_eta(p), params, MaxIterations(args.iterations), seed=seed).cost
                else:
                    budget = regime.removeprefix("LS@")
                    seconds = float(budget.removesuffix("ms")) / 1e3 if budget.endswith("ms") else float(budget) * t_ref
                    clock = MaxRuntime(seconds)
                    cost = solve(p.cost, make_eta(p), ColonyParams(beta=beta), clock, seed=seed).cost
                out[heur, regime].append(cost)
    return out


Gaps = dict[tuple[str, str, str], list[float]]  # (instance, heuristic, regime) -> one per colony seed


def collect(args: argparse.Namespace) -> Gaps:
    """Plan every instance with both heuristics in every regime; print a line each."""
    model = load_model()
    print(f"model {model.ref.name}/{model.ref.version} ({model.ref.sha256[:12]}), beta {model.beta}")
    heuristics: dict[str, Heuristic] = {"expert": (lambda p: expert_heuristic(p.cost), ColonyParams.beta),
                                        "neural": (model.heuristic, model.beta)}
    regimes = (["no-LS"] if args.iterations > 0 else []) + [f"LS@{f:g}" for f in args.fractions] \
        + [f"LS@{ms:g}ms" for ms in args.budgets_ms]
    warm_up(heuristics)
    gaps: Gaps = {}
    for block in args.seed:
        for name in args.sets:
            for label, p in problems(name, args.instances, block):
                label = label if len(args.seed) == 1 else f"{label}@{block}"
                _, ref, t_ref = lkh3(p.cost)
                costs = plan_instance(p, t_ref, heuristics, regimes, args)
                line = [f"{label} (LKH {t_ref:.2f}s)"]
                for regime in regimes:
                    g = {h: [c / ref - 1 for c in costs[h, regime]] for h in heuristics}
                    if ("greedy", regime) in costs:
                        g["greedy"] = [c / ref - 1 for c in costs["greedy", regime]]
                    gaps.update({(label, h, regime): v for h, v in g.items()})
                    line.append(f"{regime} " + " vs ".join(f"{100 * np.mean(v):+.3f}%" for v in g.values()))
                print(" | ".join(line), flush=True)
    return gaps


def paired(diff: np.ndarray) -> tuple[float, float]:
    """Mean of per-instance differences and the half-width of its 95% t-interval."""
    n = len(diff)
    half = float(stats.t.ppf(0.975, n - 1) * diff.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return float(diff.mean()), half


def interval(diff: np.ndarray, digits: int = 3, unit: str = "") -> str:
    """'mean [low, high]' of per-instance differences (fractions, printed x 100)."""
    m, half = paired(diff)
    return f"{100 * m:+.{digits}f}{unit} [{100 * (m - half):+.{digits}f}, {100 * (m + half):+.{digits}f}]"


def summarise(gaps: Gaps) -> str:
    """The tables of bench/RESULTS.md: mean gaps per set, then neural - expert paired
    per instance (mean over its seeds) with a 95% confidence interval."""
    labels = list(dict.fromkeys(k[0] for k in gaps))
    heuristics = list(dict.fromkeys(k[1] for k in gaps))
    regimes = list(dict.fromkeys(k[2] for k in gaps))
    sets = list(dict.fromkeys(lab.split("#")[0] for lab in labels))
    by_set = {name: [lab for lab in labels if lab.split("#")[0] == name] for name in sets}
    by_set["**all**"] = labels
    mean = {k: float(np.mean(v)) for k, v in gaps.items()}
    cols = [(r, h) for r in regimes for h in heuristics if (labels[0], h, r) in gaps]
    out = ["| set | " + " | ".join(f"{h}, {r}" for r, h in cols) + " |", "|---|" + "---|" * len(cols)]
    for name, mine in by_set.items():
        cells = [f"{100 * np.mean([mean[lab, h, r] for lab in mine]):+.3f}%" for r, h in cols]
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    out += ["", ("neural - expert per instance (mean over seeds), gap points, mean [95% CI]; "
                 "then instances where neural is better / worse / tied:"), "",
            "| set | " + " | ".join(regimes) + " |", "|---|" + "---|" * len(regimes)]
    for name, mine in by_set.items():
        cells = []
        for r in regimes:
            diff = np.array([mean[lab, "neural", r] - mean[lab, "expert", r] for lab in mine])
            cell = interval(diff, digits=4)
            if name == "**all**":
                tol = 1e-7
                cell += f"; {(diff < -tol).sum()} / {(diff > tol).sum()} / {(abs(diff) <= tol).sum()}"
            cells.append(cell)
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    if "greedy" in heuristics:
        out += ["", ("without local search, each heuristic's answer - the nearest-neighbour tour, gap points, "
                     "mean [95% CI]; instances where the answer is better / not:"), "",
                "| set | expert | neural |", "|---|---|---|"]
        for name, mine in by_set.items():
            cells = []
            for h in ("expert", "neural"):
                diff = np.array([mean[lab, h, "no-LS"] - mean[lab, "greedy", "no-LS"] for lab in mine])
                cells.append(f"{interval(diff)}; {(diff < -1e-9).sum()} / {(diff >= -1e-9).sum()}")
            out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def write_csv(path: Path, gaps: Gaps) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["instance", "heuristic", "regime", "seed", "gap"])
        for (lab, h, r), v in gaps.items():
            w.writerows([lab, h, r, s + 1, f"{g:.8f}"] for s, g in enumerate(v))


def read_csv(path: Path) -> Gaps:
    gaps: Gaps = defaultdict(list)
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            gaps[row["instance"], row["heuristic"], row["regime"]].append(float(row["gap"]))
    return dict(gaps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="+", default=["wh100", "wh200", "wh500", "tsp200", "tsp500"])
    ap.add_argument("--instances", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=3, help="colony seeds per instance and heuristic")
    ap.add_argument("--iterations", type=int, default=100, help="no-LS budget (0: no no-LS runs)")
    ap.add_argument("--ants", type=int, default=32, help="no-LS ants")
    ap.add_argument("--fractions", type=float, nargs="*", default=[0.2, 1.0],
                    help="LS budgets as fractions of LKH-3's time")
    ap.add_argument("--budgets-ms", type=float, nargs="*", default=[],
                    help="LS budgets in milliseconds of wall time (real-time requests)")
    ap.add_argument("--seed", type=int, nargs="+", default=[5000],
                    help="first instance seed of each block of instances (several: pooled)")
    ap.add_argument("--csv", type=Path, help="write every run's gap here")
    ap.add_argument("--from-csv", type=Path, help="only summarise the runs recorded in this file")
    args = ap.parse_args()

    if args.from_csv:
        print(summarise(read_csv(args.from_csv)))
        return
    gaps = collect(args)
    seeds = ", ".join(f"{s}+" for s in args.seed)
    print(f"\ninstances per set: {args.instances * len(args.seed)} (seeds {seeds}), colony seeds: {args.seeds}; "
          f"no-LS: {args.ants} ants x {args.iterations} iterations; LS@f: f x LKH-3's time\n")
    print(summarise(gaps))
    if args.csv:
        write_csv(args.csv, gaps)


if __name__ == "__main__":
    main()
