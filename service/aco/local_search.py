"""Compiled local search on closed tours: 2-opt, Or-opt, Or-3opt and a local double bridge.

Tours are int32 arrays of stop indices (a cycle; position 0 is arbitrary), ``pos`` is
the inverse permutation. Costs are a dense float64 (n, n) matrix that may be
asymmetric (one-way aisles): every move is priced exactly in the tour's orientation,
2-opt's reversed segment included (prefix sums ``F``/``B`` of the forward/backward arc
costs along the tour), and Or-opt and the double bridge are built from rotations,
which keep every arc's direction.

Neighbour lists ``cand`` (out-neighbours by cost) and ``cand_in`` (in-neighbours) hold
the k best per stop; a FIFO queue of active stops plays the role of don't-look bits.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_EPS = 1e-10


@nb.njit(cache=True, nogil=True)
def _reverse(t, pos, p, q):  # pragma: no cover - compiled
    """Reverse the cyclic run of positions p..q in place."""
    n = t.shape[0]
    length = (q - p) % n + 1
    for k in range(length // 2):
        i = (p + k) % n
        j = (q - k) % n
        a = t[i]
        b = t[j]
        t[i] = b
        t[j] = a
        pos[b] = i
        pos[a] = j


@nb.njit(cache=True, nogil=True)
def _prefix(t, cost, F, B):  # pragma: no cover
    """F[k]: forward arc costs t[0]->t[1]..t[k-1]->t[k]; B the same arcs backwards."""
    n = t.shape[0]
    F[0] = 0.0
    B[0] = 0.0
    for k in range(n):
        a = t[k]
        b = t[(k + 1) % n]
        F[k + 1] = F[k] + cost[a, b]
        B[k + 1] = B[k] + cost[b, a]


@nb.njit(cache=True, nogil=True)
def _run(P, p, q, n):  # pragma: no cover
    """Sum of the arcs from position p to position q along the tour (cyclic)."""
    if p <= q:
        return P[q] - P[p]
    return P[n] - P[p] + P[q]


@nb.njit(cache=True, nogil=True)
def _push(city, queue, inq, state):  # pragma: no cover
    """Activate a stop (clear its don't-look bit). state = [head, count]."""
    if inq[city]:
        return
    n = queue.shape[0]
    queue[(state[0] + state[1]) % n] = city
    state[1] += 1
    inq[city] = True


@nb.njit(cache=True, nogil=True)
def _two_opt(a, t, pos, cost, cand, asym, F, B, queue, inq, state):  # pragma: no cover
    """Best-first 2-opt around stop a; applies the first improving move. Returns delta."""
    n = t.shape[0]
    i = pos[a]
    for direction in range(2):
        if direction == 0:
            b = t[(i + 1) % n]  # a -> b, cut (a,b) and (c,d=succ c)
            base = cost[a, b]
        else:
            b = t[(i - 1) % n]  # b -> a, cut (b,a) and (d=pred c,c)
            base = cost[b, a]
        for r in range(cand.shape[1]):
            c = cand[a, r]
            if cost[a, c] >= base:
                break
            if c == b:
                continue
            j = pos[c]
            if direction == 0:
                d = t[(j + 1) % n]
                if d == a:
                    continue
                p, q = (i + 1) % n, j  # reverse b..c
                delta = cost[a, c] + cost[b, d] - cost[a, b] - cost[c, d]
            else:
                d = t[(j - 1) % n]
                if d == a:
                    continue
                p, q = i, (j - 1) % n  # reverse a..d
                delta = cost[b, d] + cost[a, c] - cost[b, a] - cost[d, c]
            if asym:
                delta += _run(B, p, q, n) - _run(F, p, q, n)
            if delta < -_EPS:
                if not asym and 2 * ((q - p) % n + 1) > n:
                    _reverse(t, pos, (q + 1) % n, (p - 1) % n)  # same cycle, fewer swaps
                else:
                    _reverse(t, pos, p, q)
                if asym:
                    _prefix(t, cost, F, B)
                _push(a, queue, inq, state)
                _push(b, queue, inq, state)
                _push(c, queue, inq, state)
                _push(d, queue, inq, state)
                return delta
    return 0.0


@nb.njit(cache=True, nogil=True)
def _or_opt(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state):  # pragma: no cover
    """Move the run of 1-3 stops starting at a elsewhere, forwards or reversed."""
    n = t.shape[0]
    i = pos[a]
    for L in range(1, 4):
        if L + 3 > n:
            break
        e = (i + L - 1) % n
        s0 = a
        se = t[e]
        p = t[(i - 1) % n]
        nx = t[(e + 1) % n]
        gain = cost[p, s0] + cost[se, nx] - cost[p, nx]
        if gain <= _EPS:
            continue
        fwd_int = 0.0
        rev_int = 0.0
        for k in range(L - 1):
            x = t[(i + k) % n]
            y = t[(i + k + 1) % n]
            fwd_int += cost[x, y]
            rev_int += cost[y, x]
        for side in range(2):
            for r in range(cand.shape[1]):
                if side == 0:
                    v = cand[se, r]  # new arc se -> v
                    u = t[(pos[v] - 1) % n]
                else:
                    u = cand_in[s0, r]  # new arc u -> s0
                    v = t[(pos[u] + 1) % n]
                # u, v must lie outside the run, and not be its current place.
                if (pos[u] - i) % n < L or (pos[v] - i) % n < L or u == p:
                    continue
                d_fwd = cost[u, s0] + cost[se, v] - cost[u, v] - gain
                d_rev = cost[u, se] + cost[s0, v] - cost[u, v] - gain + rev_int - fwd_int
                rev = d_rev < d_fwd
                delta = d_rev if rev else d_fwd
                if delta >= -_EPS:
                    continue
                pu = pos[u]
                pv = pos[v]
                m_fwd = (pu - e) % n  # stops nx..u the run would pass going forwards
                m_bwd = (i - pv) % n  # stops v..p going backwards
                if m_fwd <= m_bwd:
                    if rev:  # [S M] -> [M S^r]
                        _reverse(t, pos, i, pu)
                        _reverse(t, pos, i, (i + m_fwd - 1) % n)
                    else:  # [S M] -> [M S]
                        _reverse(t, pos, i, e)
                        _reverse(t, pos, (e + 1) % n, pu)
                        _reverse(t, pos, i, pu)
                else:
                    if rev:  # [M S] -> [S^r M]
                        _reverse(t, pos, pv, e)
                        _reverse(t, pos, (pv + L) % n, e)
                    else:  # [M S] -> [S M]
                        _reverse(t, pos, pv, (i - 1) % n)
                        _reverse(t, pos, i, e)
                        _reverse(t, pos, pv, e)
                if asym:
                    _prefix(t, cost, F, B)
                _push(p, queue, inq, state)
                _push(nx, queue, inq, state)
                _push(u, queue, inq, state)
                _push(v, queue, inq, state)
                _push(s0, queue, inq, state)
                _push(se, queue, inq, state)
                return delta
    return 0.0


@nb.njit(cache=True, nogil=True)
def _swap_blocks(t, pos, start, len1, len2):  # pragma: no cover
    """[X Y] -> [Y X] for adjacent runs of len1 and len2 stops from position start."""
    n = t.shape[0]
    _reverse(t, pos, start, (start + len1 - 1) % n)
    _reverse(t, pos, (start + len1) % n, (start + len1 + len2 - 1) % n)
    _reverse(t, pos, start, (start + len1 + len2 - 1) % n)


@nb.njit(cache=True, nogil=True)
def _or3(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state):  # pragma: no cover
    """Or-3opt: swap the adjacent runs b..p and c..e after a (no reversal).

    Cuts (a,b), (p,c), (e,f) and joins (a,c), (e,b), (p,f): a 3-opt move that keeps
    every arc's direction, the one that matters most on one-way aisles.
    """
    n = t.shape[0]
    i = pos[a]
    b = t[(i + 1) % n]
    for r in range(cand.shape[1]):
        c = cand[a, r]
        g1 = cost[a, b] - cost[a, c]
        if g1 <= _EPS:
            break
        rc = (pos[c] - i) % n
        if rc < 2:
            continue
        p = t[(pos[c] - 1) % n]
        for r2 in range(cand_in.shape[1]):
            e = cand_in[b, r2]
            re = (pos[e] - i) % n
            if re < rc:
                continue
            f = t[(pos[e] + 1) % n]
            delta = cost[a, c] + cost[e, b] + cost[p, f] - cost[a, b] - cost[p, c] - cost[e, f]
            if delta < -_EPS:
                lb, lc = rc - 1, re - rc + 1
                lr = n - lb - lc
                if lb + lc <= lc + lr and lb + lc <= lr + lb:
                    _swap_blocks(t, pos, (i + 1) % n, lb, lc)
                elif lc + lr <= lr + lb:
                    _swap_blocks(t, pos, (i + rc) % n, lc, lr)
                else:
                    _swap_blocks(t, pos, (i + re + 1) % n, lr, lb)
                if asym:
                    _prefix(t, cost, F, B)
                for x in (a, b, c, p, e, f):
                    _push(x, queue, inq, state)
                return delta
    return 0.0


@nb.njit(cache=True, nogil=True)
def _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state):  # pragma: no cover
    """Apply improving moves until no active stop has one. Returns the total delta."""
    n = t.shape[0]
    total = 0.0
    while state[1] > 0:
        a = queue[state[0]]
        state[0] = (state[0] + 1) % n
        state[1] -= 1
        inq[a] = False
        d = _two_opt(a, t, pos, cost, cand, asym, F, B, queue, inq, state)
        if d == 0.0:
            d = _or_opt(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state)
        if d == 0.0:
            d = _or3(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state)
        total += d
    return total


@nb.njit(cache=True, nogil=True)
def tour_cost(t, cost):  # pragma: no cover
    """Cost of the closed tour t."""
    n = t.shape[0]
    s = 0.0
    for k in range(n):
        s += cost[t[k], t[(k + 1) % n]]
    return s


@nb.njit(cache=True, nogil=True)
def local_search(t, cost, cand, cand_in, asym):  # pragma: no cover
    """Descend from tour t (modified in place) to a 2-opt/Or-opt local optimum.

    Returns the new tour cost. Never worsens the tour: only improving moves apply.
    """
    n = t.shape[0]
    if n < 5:
        return tour_cost(t, cost)
    pos = np.empty(n, np.int32)
    for k in range(n):
        pos[t[k]] = k
    F = np.empty(n + 1)
    B = np.empty(n + 1)
    if asym:
        _prefix(t, cost, F, B)
    queue = np.empty(n, np.int32)
    inq = np.zeros(n, np.bool_)
    state = np.zeros(2, np.int64)
    for k in range(n):
        _push(t[k], queue, inq, state)
    _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state)
    return tour_cost(t, cost)


@nb.njit(cache=True, nogil=True)
def iterated_local_search(t, cost, cand, cand_in, asym, kicks, max_segment, seed):  # pragma: no cover
    """Local double-bridge kicks, each followed by local search; keep improvements.

    ``t`` must be a local optimum on entry (run :func:`local_search` first); it is
    replaced by the best tour found. A kick swaps two adjacent runs of at most
    ``max_segment`` stops, [A B] -> [B A]: a double bridge that keeps arc directions.
    Returns the best cost.
    """
    n = t.shape[0]
    best_cost = tour_cost(t, cost)
    if n < 8:
        return best_cost
    np.random.seed(seed)
    best = t.copy()
    pos = np.empty(n, np.int32)
    for k in range(n):
        pos[t[k]] = k
    F = np.empty(n + 1)
    B = np.empty(n + 1)
    if asym:
        _prefix(t, cost, F, B)
    queue = np.empty(n, np.int32)
    inq = np.zeros(n, np.bool_)
    state = np.zeros(2, np.int64)
    seg = max(1, min(max_segment, (n - 2) // 2))
    for _ in range(kicks):
        i = np.random.randint(n)
        l1 = 1 + np.random.randint(seg)
        l2 = 1 + np.random.randint(seg)
        a0, ae = (i + 1) % n, (i + l1) % n
        b0, be = (i + l1 + 1) % n, (i + l1 + l2) % n
        x, y = t[i], t[(i + l1 + l2 + 1) % n]
        ca0, cae, cb0, cbe = t[a0], t[ae], t[b0], t[be]
        delta = (
            cost[x, cb0] + cost[cbe, ca0] + cost[cae, y]
            - cost[x, ca0] - cost[cae, cb0] - cost[cbe, y]
        )
        _reverse(t, pos, a0, ae)
        _reverse(t, pos, b0, be)
        _reverse(t, pos, a0, be)
        if asym:
            _prefix(t, cost, F, B)
        for c in (x, y, ca0, cae, cb0, cbe):
            _push(c, queue, inq, state)
        delta += _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state)
        if delta < -_EPS:
            best_cost += delta
            best[:] = t
        else:
            t[:] = best
            for k in range(n):
                pos[t[k]] = k
            if asym:
                _prefix(t, cost, F, B)
    t[:] = best
    return tour_cost(t, cost)
