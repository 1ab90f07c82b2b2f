"""The service's plans run BLAS and torch on their own thread (service.model.threads)."""

from __future__ import annotations

import pytest
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from service.config import Settings
from service.runtime.service import Service


@pytest.fixture
def library_threads():
    """Give BLAS and torch back the thread counts they had: other tests train with them."""
    blas = {lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}
    torch_threads = torch.get_num_threads()
    yield
    for count in set(blas.values()):
        threadpool_limits(limits=count, user_api="blas")
    torch.set_num_threads(torch_threads)


def test_a_service_keeps_matrix_products_on_the_planning_thread(library_threads):
    threadpool_limits(limits=2, user_api="blas")
    torch.set_num_threads(2)
    Service(Settings(warmup=False, workers=1))
    blas = [lib for lib in threadpool_info() if lib["user_api"] == "blas"]
    assert blas, "numpy's BLAS is not visible to threadpoolctl"
    assert all(lib["num_threads"] == 1 for lib in blas)
    assert torch.get_num_threads() == 1
