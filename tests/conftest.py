"""Shared fixtures: settings on a temporary store, a client, small request factories."""

from __future__ import annotations

import copy
import os
import tempfile
import time
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

# Every app a test makes keeps its job store in a folder of this run, never in ~/.local.
os.environ.setdefault("NAHACO_DATA_DIR", tempfile.mkdtemp(prefix="nahaco-tests-"))

from service.api.app import create_app  # noqa: E402
from service.config import Settings  # noqa: E402


def tiny_warehouse() -> dict:
    """Two levels of a 3x2 grid joined by one lift; a one-way edge; traffic on some edges.

    Level 0:  a - b - c      Level 1:  d - e
              |       |                |
              f ----- g                h
    """
    nodes = [
        {"id": "a", "x": 0, "y": 0, "z": 0}, {"id": "b", "x": 1, "y": 0, "z": 0},
        {"id": "c", "x": 2, "y": 0, "z": 0}, {"id": "f", "x": 0, "y": 1, "z": 0},
        {"id": "g", "x": 2, "y": 1, "z": 0}, {"id": "d", "x": 0, "y": 0, "z": 3},
        {"id": "e", "x": 1, "y": 0, "z": 3}, {"id": "h", "x": 0, "y": 1, "z": 3},
    ]
    edges = [
        {"source": "a", "target": "b", "traffic": 10},
        {"source": "b", "target": "c", "traffic": 4, "capacity": 8},
        {"source": "a", "target": "f"},
        {"source": "f", "target": "g", "length": 2.5},
        {"source": "c", "target": "g", "directed": True, "traffic": 2},
        {"source": "g", "target": "c", "length": 4.0},
        {"source": "a", "target": "d", "free_flow_time": 6.0, "traffic": 5},
        {"source": "d", "target": "e", "traffic": 1},
        {"source": "d", "target": "h"},
    ]
    return {"nodes": nodes, "edges": edges}


def tiny_request(**solver) -> dict:
    return {
        "warehouse": tiny_warehouse(),
        "depot": "a",
        "cargo": [
            {"id": "p1", "node": "c", "size": 1.0, "weight": 10.0},
            {"id": "p2", "node": "g", "size": 0.5, "weight": 2.0, "special": 2.0},
            {"id": "p3", "node": "e", "size": 2.0, "weight": 5.0},
            {"id": "p4", "node": "h"},
        ],
        "cost_model": {"alpha": 0.5, "beta": 0.1, "gamma": 1.0, "delta": 0.5},
        "solver": {"iterations": 5, "seed": 7, **solver},
    }


@pytest.fixture
def request_body() -> dict:
    return copy.deepcopy(tiny_request())


@pytest.fixture
def settings(tmp_path) -> Settings:
    """Expert-only settings on an empty temporary store, no background warm-up."""
    return Settings(model_store=tmp_path / "store", warmup=False, data_dir=tmp_path / "data")


@pytest.fixture
def client(settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def wait_ready(client: TestClient, seconds: float = 120.0) -> dict:
    deadline = time.time() + seconds
    while True:
        r = client.get("/readyz")
        if r.status_code == 200 or time.time() > deadline:
            return r.json()
        time.sleep(0.1)
