"""Compiled passes over the (n, n) matrices that allocate nothing beyond their result.

At 2,000 stops every matrix is 32 MB; numpy's versions of these (argpartition, where,
clip, allclose) made two to three temporaries of that size each.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def top_k(score, k, largest):  # pragma: no cover - compiled
    """(n, k) int32: per row the k best columns by ``score`` (largest or smallest), best
    first, ties by column; the diagonal excluded."""
    n = score.shape[0]
    out = np.empty((n, k), np.int32)
    best_k_into(score, None, -1.0 if largest else 1.0, False, out, np.empty(k))
    return out


@nb.njit(cache=True, nogil=True)
def best_k_into(score, cols, sign, skip_inf, out, vals):  # pragma: no cover - compiled
    """out[i]: per row i the k (out's width) columns of ``cols`` (None: every column) of
    least sign * score, best first, ties by their order in ``cols``; the row's own column
    excluded, and with ``skip_inf`` those of infinite score (where fewer are left, out keeps
    what it held). ``vals`` (k,): scratch. One pass per row, inserting into a sorted prefix.
    (numba compiles cols=None on its own, without the lookup: 15% faster at 2,000 stops.)"""
    n, k = out.shape
    m = score.shape[1] if cols is None else cols.shape[0]
    for i in range(n):
        size = 0
        for q in range(m):
            j = q if cols is None else cols[q]
            if j == i:
                continue
            v = sign * score[i, j]
            if skip_inf and v == np.inf:
                continue
            if size < k:
                p = size
                size += 1
            elif v < vals[k - 1]:
                p = k - 1
            else:
                continue
            while p > 0 and vals[p - 1] > v:
                vals[p] = vals[p - 1]
                out[i, p] = out[i, p - 1]
                p -= 1
            vals[p] = v
            out[i, p] = j


def sorted_columns(score: np.ndarray, cols: np.ndarray, own_first: bool) -> np.ndarray:
    """(n, len(cols)) int32: per row i every column of ``cols`` by ascending score, ties by
    their order in ``cols`` (a stable sort's order); with ``own_first`` column i leads row i
    where ``cols`` holds it. numpy's stable argsort of the rows took 4.4 ms at 300
    customers, its quicksort (vectorised) 1.3 ms, so the rows take the quicksort and a
    compiled pass puts each run of equal scores back in column order."""
    keys = score[:, cols]
    if own_first:
        keys[cols, np.arange(len(cols))] = -np.inf  # row cols[q] holds its own column at q
    order = np.argsort(keys, axis=1)
    _ties_in_order(keys, order)
    return cols[order].astype(np.int32)


@nb.njit(cache=True, nogil=True)
def _ties_in_order(keys, order):  # pragma: no cover - compiled
    """Within each row of ``order`` (sorting the row of ``keys``), every run of equal keys
    in ascending index order, as a stable sort leaves it."""
    n, m = order.shape
    for i in range(n):
        q = 0
        while q < m:
            e = q + 1
            while e < m and keys[i, order[i, e]] == keys[i, order[i, q]]:
                e += 1
            if e - q > 1:
                order[i, q:e] = np.sort(order[i, q:e])
            q = e


@nb.njit(cache=True, nogil=True)
def _value(a, reciprocal):  # pragma: no cover - compiled
    if not reciprocal:
        return a
    return 1.0 / a if a != 0.0 else np.inf


@nb.njit(cache=True, nogil=True)
def normalised_power(eta, beta, reciprocal=False):  # pragma: no cover - compiled
    """eta ** beta after scaling to max 1, infinite entries (zero-cost legs) capped at 1e3,
    all clipped to [1e-12, 1e3] first and at least 1e-300 after. With ``reciprocal`` the
    matrix given is a cost and eta is 1 / cost (Eq. 7), never materialised."""
    n, m = eta.shape
    top = 0.0
    for i in range(n):
        for j in range(m):
            x = _value(eta[i, j], reciprocal)
            if np.isfinite(x) and x > top:
                top = x
    if top == 0.0:
        top = 1.0
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            x = _value(eta[i, j], reciprocal)
            y = x / top if np.isfinite(x) else 1e3
            out[i, j] = min(max(y, 1e-12), 1e3)
    # The power in a pass of its own, and none for the usual exponents: with pow() in the
    # loop above the whole pass ran unvectorised, 20-28 ms instead of 3-4 on 1,000 stops.
    # y * y is the correctly rounded square (numba's pow was off by an ulp on 0.07% of
    # entries).
    if beta != 1.0:
        for i in range(n):
            for j in range(m):
                y = out[i, j]
                out[i, j] = max(y * y if beta == 2.0 else y**beta, 1e-300)
    return out


@nb.njit(cache=True, nogil=True)
def is_symmetric(a, tol):  # pragma: no cover - compiled
    """Whether a[i, j] == a[j, i] within tol + tol * |a[j, i]| everywhere (np.allclose's rule)."""
    n = a.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            x = a[i, j]
            y = a[j, i]
            if x == y:
                continue
            if not abs(x - y) <= tol + tol * abs(y):
                return False
    return True
