"""The overload benchmark's checks, against a real default service process."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_sixteen_concurrent_500_cargo_plans():
    """Every 200 within its deadline +25%, every other answer an immediate 503 with an
    integer Retry-After, /healthz within 1 s throughout, healthy after."""
    from bench.overload import main

    assert main([]) == 0
