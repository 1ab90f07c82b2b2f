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
