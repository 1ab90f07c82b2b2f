"""The re-planning benchmark's simulation keeps its books: a few minutes of a small shift."""

from __future__ import annotations

import dataclasses

import pytest

from bench.families import Family
from bench.replan import Scenario, Shift, changed_stops, run, scenario_requests
from service.config import Settings
from service.planning.planner import Planner

SMALL = Scenario(hours=0.05, backlog=12, rate=200.0, agvs=5, breakdowns=2, time_limit_ms=60,
                 warehouse=Family(cargo=0, agvs=5, levels=2, aisles=6, bays=10, cross_every=5, lifts=1))


@pytest.fixture(scope="module")
def planner(tmp_path_factory) -> Planner:
    return Planner(Settings(model_store=tmp_path_factory.mktemp("store"), warmup=False))


def test_every_mode_serves_released_orders_once_and_counts_its_changes(planner):
    warehouse, orders, broken = scenario_requests(SMALL, 1)
    for mode, penalty in (("scratch", 0.0), ("stable", 1e6)):
        shift = Shift(SMALL, warehouse, orders, mode, planner, penalty)
        for i, t in enumerate(range(0, 180, 30)):
            if i == 2:
                shift.break_down(float(t), broken[0][1])
            shift.replan(float(t), seed=i)
        shift.drive(180.0)
        assert shift.picked and all(start >= shift.orders[c].released - 1e-6 for c, start in shift.picked.items())
        on_board = [c for a in shift.agvs for c in a.on_board]
        assert len(on_board) == len(set(on_board)) and set(on_board) <= set(shift.picked)
        assert shift.cost > 0 and len(shift.latency) == 6
        if mode == "stable":  # a penalty far above any leg: no published stop moves
            assert sum(c[0] + c[1] for c in shift.changed) == 0


def test_changed_stops_counts_moves_reorders_and_drops():
    published = {"a": ["x", "y", "z"], "b": ["w"]}
    after = {"a": ["c", "z", "x", "y"], "b": ["q"], "c": ["w"]}
    assert changed_stops(published, after).tolist() == [1.0, 1.0, 0.0, 4.0]
    assert changed_stops(published, {"a": ["x"]}).tolist() == [0.0, 0.0, 3.0, 4.0]


def test_the_table_runs(planner):
    out = run(dataclasses.replace(SMALL, hours=0.02, reference_ms=100), 2, ["warm", "stable"], 1, planner, (5.0,))
    assert set(out) == {"warm", "stable 5"}
    assert out["warm"]["replans"] == 3 + SMALL.breakdowns and len(out["warm"]["vs_5s"]) > 0


def test_a_state_with_nothing_open_is_not_planned(planner):
    warehouse, orders, _ = scenario_requests(SMALL, 1)
    shift = Shift(SMALL, warehouse, [], "warm", planner)
    body, plan = shift.replan(0.0, seed=0)
    assert body["cargo"] == [] and plan is None and shift.plans == 0
