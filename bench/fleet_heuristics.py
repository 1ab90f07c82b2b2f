"""Neural vs expert heuristic on warehouse fleets, same request, paired per instance.

    python -m bench.fleet_heuristics --seconds 1 5 --csv bench/figures/fleet-heuristics-runs.csv
    python -m bench.fleet_heuristics --versions 3 4 --seconds 1 5      # two models against the same Eq. 7 plans
    python -m bench.fleet_heuristics --from-csv bench/figures/fleet-heuristics-runs.csv

Every instance of the fleet families (:mod:`bench.families`, full cost model, congestion
between routes included) is planned through the service's planner twice per budget: a
default request with ``time_limit_ms`` = the budget and ``heuristic`` expert, then the
same with ``heuristic`` neural (the model fleets plan with by default: the newest promoted
fleet model, else the route default; or ``NAHACO_MODEL_VERSION``).
With ``--versions`` each named store version plans the request after Eq. 7 (``model_version``),
in turns, so that every model is paired with the same Eq. 7 plan. The summary gives, per
model and budget, its cost over expert's minus one per instance, the mean with a 95%
t-interval, and the instances where it is better / worse.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from bench.families import FAMILIES, family_request
from bench.heuristics import interval
from service.config import Settings
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.model.threads import single_threaded_kernels
from service.planning.planner import Planner
from service.runtime import warmup
from service.store import ModelStore

# Seeds 101-105 are the fleet benchmark's report seeds (never tuned on); 106 makes six per
# family, 30 instances per budget over the five families.
SEEDS = (101, 102, 103, 104, 105, 106)

Costs = dict[tuple[str, str, str], float]  # (instance, budget, heuristic) -> total cost


def collect(args: argparse.Namespace) -> Costs:
    settings = Settings(warmup=False)
    store = ModelStore(settings.model_store, settings.model_name, settings.model_version)
    store.reload()
    single_threaded_kernels()  # as the service runs the network
    # label -> solver options; "neural": the model fleets plan with by default (a promoted
    # fleet model, else the route default)
    models = {f"v{v}": {"heuristic": "neural", "model_version": v} for v in args.versions or []} or \
        {"neural": {"heuristic": "neural"}}
    for label, options in models.items():
        model = store.get(options.get("model_version"), "fleet")
        print(f"{label}: model {model.ref.name}/{model.ref.version} ({model.purpose})")
    heuristics = {"expert": {"heuristic": "expert"}} | models
    planner = Planner(settings, store)
    for options in models.values():  # load the models before any clock starts
        planner.plan(PlanRequest.model_validate(fleet_request(30, 3, 0, solver={"time_limit_ms": 300, **options})))
    warmup.prepare(planner, neural=store.default() is not None)  # every kernel, as the service compiles them
    costs: Costs = {}
    for name in args.sets:
        for seed in args.seeds:
            label = f"{name}#{seed}"
            line = [label]
            for seconds in args.seconds:
                budget = f"{seconds:g}s"
                for h, options in heuristics.items():
                    body = family_request(name, seed, solver={"time_limit_ms": int(1000 * seconds),
                                                             "seed": args.seed, **options})
                    resp = planner.plan(PlanRequest.model_validate(body))
                    if resp.unassigned:
                        raise RuntimeError(f"{label}: {len(resp.unassigned)} cargo unassigned")
                    costs[label, budget, h] = resp.totals.cost
                expert = costs[label, budget, "expert"]
                line.append(f"{budget}: expert {expert:.1f} " + " ".join(
                    f"{m} {costs[label, budget, m]:.1f} ({100 * (costs[label, budget, m] / expert - 1):+.2f}%)"
                    for m in models))
            print(" | ".join(line), flush=True)
    return costs


def summarise(costs: Costs) -> str:
    labels = list(dict.fromkeys(k[0] for k in costs))
    budgets = list(dict.fromkeys(k[1] for k in costs))
    models = [h for h in dict.fromkeys(k[2] for k in costs) if h != "expert"]
    families = list(dict.fromkeys(lab.split("#")[0] for lab in labels))
    groups = {f: [lab for lab in labels if lab.split("#")[0] == f] for f in families} | {"**all**": labels}
    columns = [(m, b) for m in models for b in budgets]
    out = [("model / expert - 1 per instance, total cost (congestion included): mean [95% CI]; "
            "instances where the model is better / worse"), "",
           "| family | " + " | ".join(f"{m}, {b}" for m, b in columns) + " |", "|---|" + "---|" * len(columns)]
    for group, mine in groups.items():
        cells = []
        for m, b in columns:
            diff = np.array([costs[lab, b, m] / costs[lab, b, "expert"] - 1 for lab in mine])
            cells.append(f"{interval(diff, unit='%')}; {(diff < 0).sum()} / {(diff > 0).sum()}")
        out.append(f"| {group} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def write_csv(path: Path, costs: Costs) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["instance", "budget", "heuristic", "cost"])
        w.writerows([lab, b, h, f"{c:.6f}"] for (lab, b, h), c in costs.items())


def read_csv(path: Path) -> Costs:
    costs: Costs = defaultdict(float)
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            costs[row["instance"], row["budget"], row["heuristic"]] = float(row["cost"])
    return dict(costs)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="*", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS))
    ap.add_argument("--seconds", nargs="*", type=float, default=[1.0, 5.0])
    ap.add_argument("--seed", type=int, default=1, help="solver seed")
    ap.add_argument("--versions", nargs="*", type=int, help="store versions to plan with (model_version), each "
                    "against the same Eq. 7 plan; default the model fleets plan with by default")
    ap.add_argument("--csv", type=Path, help="write every plan's cost here")
    ap.add_argument("--from-csv", type=Path, help="only summarise the plans recorded in this file")
    args = ap.parse_args(argv)
    costs = read_csv(args.from_csv) if args.from_csv else collect(args)
    if args.csv and not args.from_csv:
        write_csv(args.csv, costs)
    print(summarise(costs))


if __name__ == "__main__":
    main()
