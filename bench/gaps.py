"""What the instance-set benchmarks (Solomon, Li & Lim) share: one row per instance with
each solver's cost against the best-known, a table of gaps with a mean per family, the
rows saved as JSON."""

from __future__ import annotations

import argparse
import json
import platform
from collections.abc import Callable
from pathlib import Path

import numpy as np

from service.config import Settings
from service.planning.planner import Planner
from service.runtime import warmup

# A solver on an instance: (cost, wall seconds, routes used).
Run = Callable[[object], tuple[float, float, int]]


def run_all(names: list[str], read: Callable[[str], object], solvers: dict[str, Run]) -> list[dict]:
    """Each instance through each solver, one after the other, a row printed as it lands."""
    rows = []
    for name in names:
        inst = read(name)
        row = {"instance": name, "vehicles": inst.vehicles, "bks": inst.bks}
        for solver, run in solvers.items():
            cost, elapsed, used = run(inst)
            row[solver] = {"cost": cost, "gap": cost / inst.bks - 1, "seconds": elapsed, "routes": used}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def print_gaps(rows: list[dict], solvers: list[str], title: str) -> None:
    """Gap per instance (routes used / vehicles), then the mean gap (and wall time) per
    family (the name without its two last digits: C1, RC2, lrc1) and over all."""
    print(f"\n{title}\n")
    print("| instance | " + " | ".join(solvers) + " |")
    print("|---|" + "---|" * len(solvers))
    for r in rows:
        print(f"| {r['instance']} | " + " | ".join(
            f"{100 * r[s]['gap']:+.2f}% ({r[s]['routes']}/{r['vehicles']})" for s in solvers) + " |")
    families = list(dict.fromkeys(r["instance"][:-2] for r in rows))
    for family in [*families, None]:
        sub = [r for r in rows if family is None or r["instance"][:-2] == family]
        print(f"| **{family or 'all'} ({len(sub)})** | " + " | ".join(
            f"**{100 * np.nanmean([r[s]['gap'] for r in sub]):+.2f}%** ({np.mean([r[s]['seconds'] for r in sub]):.1f} s)"
            for s in solvers) + " |")


def save(path: str | None, args: argparse.Namespace, rows: list[dict]) -> None:
    if path:
        Path(path).write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                          "args": vars(args), "rows": rows}, indent=1))


def main(argv: list[str] | None, doc: str | None, names: Callable[[], list[str]], read: Callable[[str], object],
         request: Callable[[object, float, int], dict], solvers: Callable[[argparse.Namespace, object], dict[str, Run]],
         title: str) -> None:
    """The command line: ``--seconds``, ``--names``, ``--solvers``, ``--seed``, ``--json``;
    the planner's kernels compiled (or loaded) on the first instance before any clock runs.
    ``solvers(args, planner)`` gives each solver's run; ``title`` is formatted with ``n``
    (instances) and ``seconds``."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--names", nargs="*")
    ap.add_argument("--solvers", nargs="*", default=["nahaco", "pyvrp"], choices=["nahaco", "pyvrp"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    planner = Planner(Settings(warmup=False))
    todo = args.names or names()
    # Every kernel before any clock starts: a time-limited warm-up on a cold cache stops after
    # its first round and leaves the kernels it did not reach to compile inside the first
    # timed plan (C101 took 24.5 s of its 5 s and missed its best-known by 8%).
    warmup.prepare(planner)
    runs = solvers(args, planner)
    rows = run_all(todo, read, {s: runs[s] for s in args.solvers})
    print_gaps(rows, args.solvers, title.format(n=len(rows), seconds=args.seconds))
    save(args.json, args, rows)
