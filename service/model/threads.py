"""Matrix products on the thread that asks for them.

numpy's OpenBLAS and torch each keep a pool of one thread per core for products big
enough to split, and the lean runtime's (E, 32) x (32, 32) products are. In the service
the cores belong to the planning pool: with a plan searching on the other core, the
split product waits for a core that is not free, and both libraries spin while they wait.
Measured on this service's 2-core machine, v1's forward at 100 stops with a busy thread
beside it: 2.3 ms alone, then p50 6.3 ms and max 69 ms; at 500 stops 9.7 ms, then p50 22
and max 160. With one thread: 2.5 / 4.6 ms and 12 / 13 ms, busy or not (bench/RESULTS.md,
"Inference"). A plan's deadline is worth more than the product's idle-machine best.
"""

from __future__ import annotations

import torch
from threadpoolctl import threadpool_limits


def single_threaded_kernels() -> None:
    """BLAS and torch's intra-op work on the calling thread only, for the whole process
    (call it where a process starts serving plans; training keeps its threads)."""
    threadpool_limits(limits=1, user_api="blas")
    torch.set_num_threads(1)
