"""bench.fleet_heuristics' summary: every model against the same Eq. 7 plans."""

from __future__ import annotations

from bench.fleet_heuristics import read_csv, summarise, write_csv


def test_each_model_is_summarised_against_the_same_expert_plans(tmp_path):
    costs = {}
    for k in range(4):
        label = f"{'sparse-k8' if k < 2 else 'hot-k16'}#{101 + k}"
        costs[label, "1s", "expert"] = 100.0
        costs[label, "1s", "v3"] = 99.0  # 1% better on every instance
        costs[label, "1s", "v4"] = 102.0 if k % 2 else 100.0
    write_csv(tmp_path / "runs.csv", costs)
    assert read_csv(tmp_path / "runs.csv") == costs
    table = summarise(costs).splitlines()
    assert table[2] == "| family | v3, 1s | v4, 1s |"
    everything = table[-1]
    assert everything.startswith("| **all** | -1.000%") and everything.endswith("; 0 / 2 |")
