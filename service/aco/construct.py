"""Compiled, batched tour construction: the transition rule of Eq. 2."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def construct_tours(tau, eta_b, cand, n_ants, seed):  # pragma: no cover - compiled
    """Build ``n_ants`` closed tours from the depot (stop 0).

    Eq. 2 with alpha = 1: at stop i an ant picks j with probability proportional to
    tau[i, j] * eta_b[i, j] (eta_b = eta ** beta), over the unvisited stops of i's
    candidate list ``cand[i]``; only when every candidate is visited does it draw over
    all unvisited stops (then N_i of Eq. 2 is the whole remainder).

    Returns an (n_ants, n) int32 array of tours.
    """
    np.random.seed(seed)
    n = tau.shape[0]
    k = cand.shape[1]
    tours = np.empty((n_ants, n), np.int32)
    visited = np.zeros(n, np.bool_)
    w = np.empty(n)
    for a in range(n_ants):
        visited[:] = False
        cur = 0
        tours[a, 0] = 0
        visited[0] = True
        for step in range(1, n):
            total = 0.0
            for r in range(k):
                c = cand[cur, r]
                x = 0.0 if visited[c] else tau[cur, c] * eta_b[cur, c]
                w[r] = x
                total += x
            nxt = -1
            if total > 0.0:
                u = np.random.random() * total
                for r in range(k):
                    u -= w[r]
                    if u <= 0.0 and w[r] > 0.0:
                        nxt = cand[cur, r]
                        break
                if nxt < 0:  # rounding at the end of the wheel
                    for r in range(k - 1, -1, -1):
                        if w[r] > 0.0:
                            nxt = cand[cur, r]
                            break
            else:
                total = 0.0
                for j in range(n):
                    x = 0.0 if visited[j] else tau[cur, j] * eta_b[cur, j]
                    w[j] = x
                    total += x
                if total > 0.0:
                    u = np.random.random() * total
                    for j in range(n):
                        u -= w[j]
                        if u <= 0.0 and w[j] > 0.0:
                            nxt = j
                            break
                if nxt < 0:  # all weights zero or rounding: first unvisited
                    for j in range(n - 1, -1, -1):
                        if not visited[j]:
                            nxt = j
                            if w[j] > 0.0:
                                break
            tours[a, step] = nxt
            visited[nxt] = True
            cur = nxt
    return tours


@nb.njit(cache=True, nogil=True)
def nearest_neighbour(cost, cand):  # pragma: no cover - compiled
    """The greedy tour from the depot: always to the cheapest unvisited stop of the
    current stop's candidate list, else of all. (n,) int32; O(n k) plus the fallbacks."""
    n = cost.shape[0]
    tour = np.empty(n, np.int32)
    visited = np.zeros(n, np.bool_)
    tour[0] = 0
    visited[0] = True
    cur = 0
    for step in range(1, n):
        nxt = -1
        best = np.inf
        for r in range(cand.shape[1]):
            c = cand[cur, r]
            if not visited[c] and cost[cur, c] < best:
                best = cost[cur, c]
                nxt = c
        if nxt < 0:
            for j in range(n):
                if not visited[j] and (nxt < 0 or cost[cur, j] < best):
                    best = cost[cur, j]
                    nxt = j
        tour[step] = nxt
        visited[nxt] = True
        cur = nxt
    return tour
