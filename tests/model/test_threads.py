"""The service's plans run BLAS and torch on their own thread (service.model.threads)."""

from __future__ import annotations

import pytest
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from service.config import Settings
from service.runtime.service import Service


@pytest.fixture
def two_library_threads():
    """BLAS and torch at two threads each, and back to what they had afterwards: other
    tests train with them."""
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(2)
    with threadpool_limits(limits=2, user_api="blas"):
        yield
    torch.set_num_threads(torch_threads)


def test_a_service_keeps_matrix_products_on_the_planning_thread(two_library_threads):
    Service(Settings(warmup=False, workers=1))
    blas = [lib for lib in threadpool_info() if lib["user_api"] == "blas"]
    assert blas, "numpy's BLAS is not visible to threadpoolctl"
    assert all(lib["num_threads"] == 1 for lib in blas)
    assert torch.get_num_threads() == 1
