"""Compiled local search on closed tours: 2-opt, Or-opt, Or-3opt, sequential 3-opt and
Lin-Kernighan chains, and a local double bridge to kick a tour out of its local optimum.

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

# A move must gain more than this share of the tour's cost. An absolute tolerance let
# rounding pass for a gain once costs grew past 1e6 with near-duplicate stops (their
# arcs below the sums' last bit): 2-opt then undid and redid one move for good
# (issue 21). Each move's delta is exact to a few units in the last place of the tour's
# cost (asymmetric moves read prefix sums of it), far below this.
_REL_EPS = 1e-12
# No descent applies more moves than this many per stop (plus a few): one from an ant's
# tour applies under one per stop, one from a random tour a few. Only a tolerance
# defeated by rounding would reach it; the bound keeps a thread's work finite whatever
# the numbers.
_MOVES_PER_STOP = 64


@nb.njit(cache=True, nogil=True)
def _tolerance(tour_cost):  # pragma: no cover
    return _REL_EPS * abs(tour_cost)


@nb.njit(cache=True, nogil=True)
def _max_moves(n):  # pragma: no cover
    return _MOVES_PER_STOP * n + 1024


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
def _reverse_shorter(t, pos, p, q):  # pragma: no cover
    """Reverse positions p..q, or the rest of the tour when that is shorter: the same
    cycle read the other way (symmetric costs only). Returns the positions reversed and
    whether it was the rest."""
    n = t.shape[0]
    flipped = 2 * ((q - p) % n + 1) > n
    if flipped:
        p, q = (q + 1) % n, (p - 1) % n
    _reverse(t, pos, p, q)
    return p, q, flipped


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
def _two_opt(a, t, pos, cost, cand, asym, F, B, queue, inq, state, eps):  # pragma: no cover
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
            if delta < -eps:
                if asym:
                    _reverse(t, pos, p, q)
                    _prefix(t, cost, F, B)
                else:
                    _reverse_shorter(t, pos, p, q)
                _push(a, queue, inq, state)
                _push(b, queue, inq, state)
                _push(c, queue, inq, state)
                _push(d, queue, inq, state)
                return delta
    return 0.0


@nb.njit(cache=True, nogil=True)
def _or_opt(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, eps):  # pragma: no cover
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
        if gain <= eps:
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
                if delta >= -eps:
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
def _or3(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, eps):  # pragma: no cover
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
        if g1 <= eps:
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
            if delta < -eps:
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
def _next(t, pos, x, fw):  # pragma: no cover
    """The stop after x when the tour is read forwards along the array (fw) or backwards."""
    n = t.shape[0]
    return t[(pos[x] + 1) % n] if fw else t[(pos[x] - 1) % n]


@nb.njit(cache=True, nogil=True)
def _left(t, pos, x, y):  # pragma: no cover
    """Position p of the tour edge {x, y}: t[p], t[p + 1] are x and y in some order."""
    n = t.shape[0]
    return pos[x] if t[(pos[x] + 1) % n] == y else pos[y]


@nb.njit(cache=True, nogil=True)
def _partner(x, t1, t2, t3, t4, t5, t6):  # pragma: no cover
    """The stop a new edge of the 3-opt move {t2,t3}, {t4,t5}, {t6,t1} joins to x (-1: none)."""
    if x == t1:
        return t6
    if x == t2:
        return t3
    if x == t3:
        return t2
    if x == t4:
        return t5
    if x == t5:
        return t4
    if x == t6:
        return t1
    return -1


@nb.njit(cache=True, nogil=True)
def _three_opt_move(t, pos, t1, t2, t3, t4, t5, t6, buf):  # pragma: no cover
    """Remove the tour edges {t1,t2}, {t3,t4}, {t5,t6}, add {t2,t3}, {t4,t5}, {t6,t1} if
    that leaves one cycle (True, applied) and not otherwise (False, untouched).

    The removed edges cut the tour into three runs A, B, C (in tour order, C ending at the
    first cut); from the end of C the new edges are followed: a valid move visits A and B
    before it comes back to C. The runs after C are rewritten in their new order and
    orientation (symmetric costs: orientation changes no cost)."""
    n = t.shape[0]
    p1 = _left(t, pos, t1, t2)
    p2 = _left(t, pos, t3, t4)
    p3 = _left(t, pos, t5, t6)
    if p1 == p2 or p2 == p3 or p1 == p3:
        return False
    if (p2 - p1) % n > (p3 - p1) % n:  # sort the cuts from p1
        p2, p3 = p3, p2
    # Runs by positions: A = p1+1..p2, B = p2+1..p3, C = p3+1..p1; each as (start
    # position, length, first stop, last stop).
    run_a = ((p1 + 1) % n, (p2 - p1) % n, t[(p1 + 1) % n], t[p2])
    run_b = ((p2 + 1) % n, (p3 - p2) % n, t[(p2 + 1) % n], t[p3])
    # Follow from C's last stop: its partner must start (or end) A or B.
    y = _partner(t[p1], t1, t2, t3, t4, t5, t6)
    if y == run_a[2] or y == run_a[3]:
        first, second = run_a, run_b
    elif y == run_b[2] or y == run_b[3]:
        first, second = run_b, run_a
    else:
        return False
    rev_first = y == first[3]
    y = _partner(first[2] if rev_first else first[3], t1, t2, t3, t4, t5, t6)
    if y != second[2] and y != second[3]:
        return False  # back to C before visiting the other run: two cycles
    rev_second = y == second[3]
    # The last run's far end must lead back to C's first stop.
    if _partner(second[2] if rev_second else second[3], t1, t2, t3, t4, t5, t6) != t[(p3 + 1) % n]:
        return False
    # Rewrite positions p1+1 .. p3 as the two runs in their new order.
    k = 0
    for s0, ln, rev in ((first[0], first[1], rev_first), (second[0], second[1], rev_second)):
        for r in range(ln):
            buf[k] = t[(s0 + (ln - 1 - r)) % n] if rev else t[(s0 + r) % n]
            k += 1
    for r in range(k):
        q = (p1 + 1 + r) % n
        t[q] = buf[r]
        pos[buf[r]] = q
    return True


@nb.njit(cache=True, nogil=True)
def _lk3(a, t, pos, cost, cand, buf, queue, inq, state, eps):  # pragma: no cover
    """A sequential 3-opt move from stop a (LK to depth 3, symmetric costs): break {t1,t2},
    join {t2,t3} with t3 a neighbour of t2, break {t3,t4}, join {t4,t5} with t5 a
    neighbour of t4, break {t5,t6}, close {t6,t1}; each partial gain must stay positive."""
    k = min(cand.shape[1], 8)
    t1 = a
    for s2 in range(2):
        t2 = _next(t, pos, t1, s2 == 0)
        g0 = cost[t1, t2]
        for r3 in range(k):
            t3 = cand[t2, r3]
            g1 = g0 - cost[t2, t3]
            if g1 <= eps:
                break
            if t3 == t1:
                continue
            for s4 in range(2):
                t4 = _next(t, pos, t3, s4 == 0)
                if t4 == t1 or t4 == t2:
                    continue
                g2 = g1 + cost[t3, t4]
                for r5 in range(k):
                    t5 = cand[t4, r5]
                    g3 = g2 - cost[t4, t5]
                    if g3 <= eps:
                        break
                    if t5 == t1 or t5 == t2 or t5 == t3:
                        continue
                    for s6 in range(2):
                        t6 = _next(t, pos, t5, s6 == 0)
                        if t6 == t1 or t6 == t2 or t6 == t3 or t6 == t4:
                            continue
                        gain = g3 + cost[t5, t6] - cost[t6, t1]
                        if gain > eps and _three_opt_move(t, pos, t1, t2, t3, t4, t5, t6, buf):
                            for x in (t1, t2, t3, t4, t5, t6):
                                _push(x, queue, inq, state)
                            return -gain
    return 0.0


# Lin-Kernighan chains: breadth at the first two levels, one choice below, this deep.
# Johnson and McGeoch's breadth; on TSP1000 (8 public instances, colony at LKH-3's time)
# breadth (8, 5) and depth 50 were no better beyond the noise, and depth 50 lost on the
# 200-stop warehouses (bench/RESULTS.md).
_LK_BREADTH = (5, 3)
_LK_DEPTH = 10


@nb.njit(cache=True, nogil=True)
def lk_scratch(k):  # pragma: no cover
    """Scratch for :func:`_lk` with neighbour lists of k: per level the options (stop,
    gain), the level's state (option count, option tried, t2, orientation, reversed
    positions p, q), the gain before it and its stops t2, t3, t4."""
    return (
        np.empty((_LK_DEPTH, k), np.int32),
        np.empty((_LK_DEPTH, k)),
        np.empty((_LK_DEPTH, 6), np.int64),
        np.empty(_LK_DEPTH),
        np.empty((_LK_DEPTH, 3), np.int64),
    )


@nb.njit(cache=True, nogil=True)
def _chain_options(t, pos, cost, cand, t1, d, floor, opt, val, meta, gain, edges):  # pragma: no cover
    """Fill level d's options, best first: joins {t2,t3} to a neighbour t3 of t2 whose
    2-opt step (t4 before t3) keeps the gain above ``floor``; the value is the gain after
    dropping {t4,t3}. An edge the chain joined is never dropped and one it dropped never
    joined again. Returns how many."""
    t2, fw, G = meta[d, 2], meta[d, 3] == 1, gain[d]
    m = 0
    for r in range(cand.shape[1]):
        t3 = cand[t2, r]
        g = G - cost[t2, t3]
        if g <= floor:
            break
        if t3 == t1 or t3 == _next(t, pos, t2, fw):
            continue
        t4 = _next(t, pos, t3, not fw)
        if t4 == t2:
            continue
        tabu = False
        for e in range(d):
            a2, a3, a4 = edges[e, 0], edges[e, 1], edges[e, 2]
            if (t4 == a2 and t3 == a3) or (t3 == a2 and t4 == a3):  # joined by the chain
                tabu = True
            if (t2 == a4 and t3 == a3) or (t3 == a4 and t2 == a3):  # dropped by the chain
                tabu = True
        if tabu:
            continue
        g += cost[t4, t3]
        # Insert by value, best first.
        k = m
        while k > 0 and val[d, k - 1] < g:
            opt[d, k] = opt[d, k - 1]
            val[d, k] = val[d, k - 1]
            k -= 1
        opt[d, k] = t3
        val[d, k] = g
        m += 1
    return m


@nb.njit(cache=True, nogil=True)
def _chain_step(t, pos, t2, t3, fw):  # pragma: no cover
    """One 2-opt step: with t2 after t1 and t4 before t3 (reading fw), drop {t1,t2} and
    {t4,t3}, join {t2,t3} and {t1,t4} by reversing t2..t4 or, when shorter, the rest.
    Returns the reversed positions and the orientation in which t4 now follows t1."""
    n = t.shape[0]
    if fw:
        p, q = pos[t2], (pos[t3] - 1) % n
    else:
        p, q = (pos[t3] + 1) % n, pos[t2]
    p, q, flipped = _reverse_shorter(t, pos, p, q)
    return p, q, fw != flipped


@nb.njit(cache=True, nogil=True)
def _lk(a, t, pos, cost, cand, lk, queue, inq, state, eps):  # pragma: no cover
    """A Lin-Kernighan move from t1 = a (symmetric costs): a chain of 2-opt steps, each
    dropping {t1,t2}, joining t2 to a neighbour t3, dropping {t4,t3} and closing {t1,t4},
    the closed tour after every step a valid one. The chain goes deeper while its gain
    stays positive and above the best closing seen; the best closing of the first chain
    that gains is applied, the steps after it undone. Breadth _LK_BREADTH at the first
    two levels, one choice below, to depth _LK_DEPTH. Returns the delta (0: no move)."""
    opt, val, meta, gain, edges = lk
    for s in range(2):
        fw = s == 0
        meta[0, 2] = _next(t, pos, a, fw)
        meta[0, 3] = 1 if fw else 0
        gain[0] = cost[a, meta[0, 2]]
        meta[0, 0] = _chain_options(t, pos, cost, cand, a, 0, eps, opt, val, meta, gain, edges)
        meta[0, 1] = 0
        best, best_d = eps, -1
        d = 0
        while d >= 0:
            breadth = _LK_BREADTH[d] if d < len(_LK_BREADTH) else 1
            if meta[d, 1] >= min(meta[d, 0], breadth):
                d -= 1  # level exhausted: undo the step above and try its next option
                if d >= 0:
                    _reverse(t, pos, meta[d, 4], meta[d, 5])
                    meta[d, 1] += 1
                continue
            t2, t3 = meta[d, 2], opt[d, meta[d, 1]]
            G = val[d, meta[d, 1]]
            t4 = _next(t, pos, t3, meta[d, 3] == 0)
            edges[d, 0], edges[d, 1], edges[d, 2] = t2, t3, t4
            p, q, fw_after = _chain_step(t, pos, t2, t3, meta[d, 3] == 1)
            meta[d, 4], meta[d, 5] = p, q
            closing = G - cost[t4, a]
            if closing > best:
                best, best_d = closing, d
            if d + 1 < _LK_DEPTH:
                meta[d + 1, 2] = t4
                meta[d + 1, 3] = 1 if fw_after else 0
                gain[d + 1] = G
                meta[d + 1, 0] = _chain_options(t, pos, cost, cand, a, d + 1, best, opt, val, meta, gain, edges)
                meta[d + 1, 1] = 0
                if meta[d + 1, 0] > 0:
                    d += 1
                    continue
            # The chain ends here: keep its best closing, or undo this step and go on.
            if best_d >= 0:
                for e in range(d, best_d, -1):
                    _reverse(t, pos, meta[e, 4], meta[e, 5])
                _push(a, queue, inq, state)
                for e in range(best_d + 1):
                    for x in range(3):
                        _push(edges[e, x], queue, inq, state)
                return -best
            _reverse(t, pos, p, q)
            meta[d, 1] += 1
    return 0.0


@nb.njit(cache=True, nogil=True)
def _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, buf, lk, deep, eps):  # pragma: no cover
    """Apply moves gaining more than ``eps`` until no active stop has one, or
    :func:`_max_moves` have applied. Returns the total delta.

    ``buf`` is (n,) int32 scratch for the 3-opt move, ``lk`` the :func:`lk_scratch` of
    the Lin-Kernighan chains, tried only when ``deep``."""
    n = t.shape[0]
    total = 0.0
    moves_left = _max_moves(n)
    while state[1] > 0 and moves_left > 0:
        a = queue[state[0]]
        state[0] = (state[0] + 1) % n
        state[1] -= 1
        inq[a] = False
        d = _two_opt(a, t, pos, cost, cand, asym, F, B, queue, inq, state, eps)
        if d == 0.0:
            d = _or_opt(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, eps)
        if d == 0.0:
            d = _or3(a, t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, eps)
        if d == 0.0 and not asym:
            d = _lk3(a, t, pos, cost, cand, buf, queue, inq, state, eps)
        if d == 0.0 and deep and not asym:
            d = _lk(a, t, pos, cost, cand, lk, queue, inq, state, eps)
        if d != 0.0:
            total += d
            moves_left -= 1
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
def local_search(t, cost, cand, cand_in, asym, ref, deep):  # pragma: no cover
    """Descend from tour t (modified in place) to a local optimum of the moves here,
    Lin-Kernighan chains included when ``deep``.

    ``ref``: a local optimum t was built near (an ant's tour near the best), and only
    the stops on arcs it lacks start the descent; an empty array: every stop does.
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
    changed = n
    if ref.shape[0] == n:
        # Only stops with an arc the reference tour (a local optimum) lacks can start
        # an improving move the reference had not already made; near enough to it, the
        # rest are left alone. Far from it (a quarter of the arcs new) they are not: the
        # moves left undone would fall on the kicks that follow, a chunk of them taking
        # as long as a whole descent.
        nxt = np.empty(n, np.int32)
        for k in range(n):
            nxt[ref[k]] = ref[(k + 1) % n]
        changed = 0
        for k in range(n):
            a = t[k]
            b = t[(k + 1) % n]
            if nxt[a] != b and (asym or nxt[b] != a):
                changed += 1
                _push(a, queue, inq, state)
                _push(b, queue, inq, state)
    if 4 * changed > n:
        for k in range(n):
            _push(t[k], queue, inq, state)
    _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, np.empty(n, np.int32),
             lk_scratch(cand.shape[1]), deep, _tolerance(tour_cost(t, cost)))
    return tour_cost(t, cost)


@nb.njit(cache=True, nogil=True)
def iterated_local_search(t, cost, cand, cand_in, asym, kicks, max_segment, seed, accept, deep):  # pragma: no cover
    """Local double-bridge kicks, each followed by local search.

    ``t`` must be a local optimum on entry (run :func:`local_search` first); it is
    replaced by the best tour found. A kick swaps two adjacent runs of at most
    ``max_segment`` stops, [A B] -> [B A]: a double bridge that keeps arc directions.
    The walk goes on from a kicked tour while it costs less than the best plus
    ``accept`` mean arcs (best / n); otherwise it returns to where it was. 0: improvements
    only. ``deep``: descents with Lin-Kernighan chains too. Returns the best cost.
    """
    n = t.shape[0]
    best_cost = tour_cost(t, cost)
    if n < 8:
        return best_cost
    np.random.seed(seed)
    best = t.copy()
    cur = t.copy()
    cur_cost = best_cost
    thr = accept * best_cost / n
    eps = _tolerance(best_cost)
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
    buf = np.empty(n, np.int32)
    lk = lk_scratch(cand.shape[1])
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
        delta += _descend(t, pos, cost, cand, cand_in, asym, F, B, queue, inq, state, buf, lk, deep, eps)
        if delta < -eps or (thr > 0.0 and cur_cost + delta < best_cost + thr):
            cur_cost += delta
            cur[:] = t
            if cur_cost < best_cost - eps:
                best_cost = cur_cost
                best[:] = t
        else:
            t[:] = cur
            for k in range(n):
                pos[t[k]] = k
            if asym:
                _prefix(t, cost, F, B)
    t[:] = best
    return tour_cost(t, cost)
