"""NAHACO: route planning for AGVs in multi-level warehouses."""

import os

# numpy asks the kernel for transparent huge pages on every large array (madvise). Where
# THP defrag is "madvise", the default of many distributions, the first touch of such an
# array can stall in direct compaction: a 2,000-stop plan under a 300 ms limit answered in
# 800-900 ms with it and in 270 ms without, the search itself no slower (bench/RESULTS.md,
# "Huge pages"). numpy reads this when it is imported; an operator's own setting wins.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

__version__ = "0.1.0"
