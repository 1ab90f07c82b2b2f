"""Matrix products on the thread that asks for them.

numpy's OpenBLAS and torch each keep a pool of one thread per core for products big
enough to split, and the lean runtime's (E, width) x (width, width) products are. In the
service the cores belong to the planning pool: with a plan searching on the other core,
the split product waits for a core that is not free, and both libraries spin while they
wait. `python -m bench.inference`, v1 as served with the other core busy (p50 / max): 8.85
/ 112 ms at 100 cargo and 26.8 / 181 ms at 500 with the pools; 2.94 / 9.87 and 14.6 / 16.5
ms with one thread, its idle figures (bench/RESULTS.md, "One thread per product"). Idle,
the pools were 10-15% faster from 500 stops up: a plan's deadline is worth more.
"""

from __future__ import annotations

import torch
from threadpoolctl import threadpool_limits


def single_threaded_kernels() -> None:
    """BLAS and torch's intra-op work on the calling thread only, for the whole process
    (call it where a process starts serving plans; training keeps its threads)."""
    threadpool_limits(limits=1, user_api="blas")
    torch.set_num_threads(1)
