"""The colony: MAX-MIN Ant System over Eq. 2-5 with compiled local search.

``solve`` takes a cost matrix and a heuristic matrix and returns a :class:`Result`; it
knows nothing of warehouses or HTTP. Stop 0 is the depot and every tour starts there.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from service.aco.construct import construct_tours, nearest_neighbour
from service.aco.local_search import iterated_local_search, local_search, tour_cost
from service.aco.matrix import is_symmetric, normalised_power, top_k
from service.aco.stop import StoppingCriterion, progress, remaining

# Kicks run in chunks of this many, with a look at the clock between: one iteration of
# n kicks takes 100 ms and more on 1,000 stops, longer than a small time limit.
_KICK_CHUNK = 64
_NO_TOUR = np.empty(0, np.int32)


@dataclass(frozen=True)
class ColonyParams:
    """Colony settings. Defaults are the ones the benchmarks in bench/ were run with."""

    n_ants: int = 8
    beta: float = 2.0  # exponent of eta in Eq. 2 (the exponent of tau is 1)
    rho: float = 0.2  # evaporation of Eq. 3
    q: float = 1.0  # deposit constant of Eq. 5
    candidates: int = 12  # k of the candidate lists
    local_search: bool = True
    ls_ants: int = 2  # best ants of each iteration that get local search
    ils_kicks: int = -1  # double-bridge kicks on each iteration's best; -1: n
    # Longest run a kick moves; -1: a tenth of the stops, at least 50, given a second
    # (on 1,000 uniform stops 100 beats 50; on warehouses of up to 500 longer runs lose).
    max_segment: int = -1
    # Every kick_best-th iteration the kicks go to the best-so-far tour (when it beats
    # the iteration's best): alternating lets iterated local search deepen the best
    # tour while the ants keep bringing new starts (see bench/RESULTS.md).
    kick_best: int = 2
    # A kick's result is kept while the tour stays within accept x the mean arc of the
    # best one (the best is always kept): the walk gets past local optima that a
    # better-only rule keeps restarting from (see bench/RESULTS.md).
    accept: float = 0.3
    # Lin-Kernighan chains in every descent: they double a kick's cost and pay in
    # searches that run to their time limit (TSP1000 at LKH-3's time: +0.20% -> +0.12%),
    # not in ones that stop at their first plateau (bench/RESULTS.md).
    lin_kernighan: bool = True
    p_best: float = 0.05  # MMAS: sets tau_min relative to tau_max
    restart_after: int = 30  # iterations without improvement before the pheromone resets

    def __post_init__(self) -> None:
        if self.n_ants < 1:
            raise ValueError(f"n_ants must be >= 1, got {self.n_ants}")
        if not 0.0 < self.rho < 1.0:
            raise ValueError(f"rho must be in (0, 1), got {self.rho}")
        if self.candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {self.candidates}")
        if self.ls_ants < 0 or self.kick_best < 0:
            raise ValueError(f"ls_ants and kick_best must be >= 0, got {self.ls_ants}, {self.kick_best}")
        if self.max_segment != -1 and self.max_segment < 1:
            raise ValueError(f"max_segment must be >= 1 or -1, got {self.max_segment}")
        if self.accept < 0.0:
            raise ValueError(f"accept must be >= 0, got {self.accept}")
        if not 0.0 < self.p_best < 1.0:
            raise ValueError(f"p_best must be in (0, 1), got {self.p_best}")


@dataclass(frozen=True)
class Result:
    """Best tour found (int32, starting at the depot), its cost and the run's story."""

    tour: np.ndarray
    cost: float
    iterations: int
    runtime: float
    history: list[float] = field(default_factory=list)  # best cost after each iteration
    exact: bool = False  # solved by enumeration (three stops or fewer): provably optimal
    phase: str = "colony"  # how far the search got: "greedy", "descent" or "colony"


def candidate_lists(score: np.ndarray, k: int, largest: bool) -> np.ndarray:
    """(n, k) int32: per row the k best columns by ``score``, best first, self excluded."""
    n = score.shape[0]
    k = max(1, min(k, n - 1))
    return top_k(np.ascontiguousarray(score, dtype=np.float64), k, largest)


def _normalise_eta(eta: np.ndarray | None, beta: float, cost: np.ndarray | None = None) -> np.ndarray:
    """eta ** beta, scaled to max 1, with infinite entries (zero-cost legs) capped; eta
    None is the expert heuristic 1 / cost (Eq. 7)."""
    if eta is None:
        return normalised_power(np.ascontiguousarray(cost, dtype=np.float64), float(beta), True)
    return normalised_power(np.ascontiguousarray(eta, dtype=np.float64), float(beta), False)


def symmetric_costs(cost: np.ndarray) -> bool:
    """Whether cost[i, j] == cost[j, i] everywhere (to 1e-12): the 3-opt and Lin-Kernighan
    moves, and the stop's patience, depend on it."""
    return bool(is_symmetric(np.ascontiguousarray(cost, dtype=np.float64), 1e-12))


class LocalSearch:
    """The compiled local search bound to one cost matrix: its neighbour lists and
    symmetry are computed once and shared by every call."""

    def __init__(self, cost: np.ndarray, k: int, deep: bool = True):
        self.cost = np.ascontiguousarray(cost, dtype=np.float64)
        self.deep = deep  # Lin-Kernighan chains too
        self.asym = not symmetric_costs(cost)
        self.cand = candidate_lists(cost, k, largest=False)
        self.cand_in = candidate_lists(cost.T, k, largest=False) if self.asym else self.cand

    def descend(self, tour: np.ndarray, near: np.ndarray | None = None) -> float:
        """Descend ``tour`` in place; ``near``: a local optimum it shares most arcs with."""
        ref = _NO_TOUR if near is None else near
        return local_search(tour, self.cost, self.cand, self.cand_in, self.asym, ref, self.deep)

    def kick(self, tour: np.ndarray, kicks: int, max_segment: int, seed: int, accept: float) -> float:
        return iterated_local_search(
            tour, self.cost, self.cand, self.cand_in, self.asym, kicks, max_segment, seed, accept, self.deep
        )


def kick_segment(n: int, max_segment: int, seconds: float = float("inf")) -> int:
    """The longest run a kick moves on n stops; ``max_segment`` -1: n / 10, at least 50,
    given a second or more (``seconds``, the time left). Longer kicks pay over many
    rounds; under a 100 ms limit on 1,000 stops they gave one answer in five 40-180 ms
    late, and 50 none (bench/RESULTS.md)."""
    if max_segment >= 1:
        return max_segment
    return max(50, n // 10) if seconds >= 1.0 else 50


def _rotate_to_depot(tour: np.ndarray) -> np.ndarray:
    return np.roll(tour, -int(np.flatnonzero(tour == 0)[0])).astype(np.int32)


def _trivial(n: int, cost: np.ndarray) -> Result:
    tour = np.arange(n, dtype=np.int32)
    if n == 3 and cost[0, 2] + cost[2, 1] + cost[1, 0] < cost[0, 1] + cost[1, 2] + cost[2, 0]:
        tour = np.array([0, 2, 1], dtype=np.int32)
    return Result(tour, float(tour_cost(tour, cost)), 0, 0.0, exact=True)


def solve(
    cost: np.ndarray,
    eta: np.ndarray | None,
    params: ColonyParams,
    stop: StoppingCriterion,
    seed: int = 0,
    observer: Callable[[int, float, np.ndarray], None] | None = None,
) -> Result:
    """Minimise the closed-tour cost with the colony.

    Parameters
    ----------
    cost
        (n, n) leg costs (Eq. 9), depot at 0; may be asymmetric.
    eta
        (n, n) heuristic of Eq. 2 (the network's output); None: the expert H of Eq. 7,
        1 / cost.
    params
        Colony settings.
    stop
        Asked after every iteration; the best tour so far is returned when it says so.
    seed
        Seeds every random draw: the same seed and work budget give the same tour.
    observer
        Called after every iteration with (iteration, best cost, best tour); it must not
        keep the tour (it changes).

    Returns
    -------
    Result
    """
    start = time.perf_counter()
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    n = cost.shape[0]
    if cost.shape != (n, n) or (eta is not None and eta.shape != (n, n)):
        raise ValueError(f"cost and eta must be square and alike, got {cost.shape} and {getattr(eta, 'shape', None)}")
    if n <= 3:
        return _trivial(n, cost)

    rng = np.random.default_rng(seed)
    eta_b = _normalise_eta(eta, params.beta, cost)
    cand = candidate_lists(eta_b, params.candidates, largest=True)
    ls = LocalSearch(cost, params.candidates, params.lin_kernighan) if params.local_search else None
    symmetric = not ls.asym if ls is not None else symmetric_costs(cost)
    kicks = n if params.ils_kicks < 0 else params.ils_kicks
    segment = kick_segment(n, params.max_segment, remaining(stop))
    # Between the steps of an iteration: stop when the clock has run out, or when it would
    # run out during the next step, judged by how long the last such step took.
    # Kicks are timed per kick and run in chunks that start at _KICK_CHUNK.
    took = {"descent": 0.0, "kick": 0.0}
    chunk = _KICK_CHUNK

    def out_of_time(step: str | None = None, times: int = 1) -> bool:
        return progress(stop) >= 1.0 or (step is not None and remaining(stop) < took[step] * times)

    def timed(step: str, run, times: int = 1):
        t = time.perf_counter()
        value = run()
        took[step] = (time.perf_counter() - t) / times
        return value

    # Anytime: a valid tour at once (nearest neighbour), then its descent, then the colony.
    best_tour = nearest_neighbour(cost, ls.cand if ls is not None else cand)
    best_cost, phase = float(tour_cost(best_tour, cost)), "greedy"
    if ls is not None and not out_of_time():
        best_cost, phase = timed("descent", lambda: ls.descend(best_tour)), "descent"
    best_local = phase == "descent"  # a local optimum: ants near it descend from their changes
    # The tour that leads the colony (its stagnation count, MAX-MIN bounds and best-so-far
    # deposits): the best one, but without local search the ants' own best, not the
    # greedy tour the answer falls back on. Ants that had not yet beaten that tour reset
    # their trails every restart_after iterations and reinforced its edges, and 500 stops
    # returned the greedy tour after 200 iterations with either heuristic
    # (bench/RESULTS.md, the ablation).
    lead_tour, lead_cost = (best_tour, best_cost) if ls is not None else (None, np.inf)
    tau = np.ones((n, n))
    tau_max = tau_min = 1.0
    history: list[float] = []
    stale = iteration = 0
    exponent = params.p_best ** (1.0 / n)
    while not out_of_time():
        iteration += 1
        phase = "colony"
        # Eq. 2: ants build tours on tau * eta^beta.
        tours = construct_tours(tau, eta_b, cand, params.n_ants, int(rng.integers(2**31)))
        costs = cost[tours, np.roll(tours, -1, axis=1)].sum(axis=1)
        descended = set()
        if ls is not None:
            near = best_tour if best_local else None
            for a in np.argsort(costs)[: params.ls_ants]:
                if out_of_time("descent"):
                    break
                costs[a] = timed("descent", lambda: ls.descend(tours[a], near))
                descended.add(int(a))
        it_best = int(np.argmin(costs))
        it_tour, it_cost = tours[it_best], float(costs[it_best])
        it_local = it_best in descended
        if ls is not None and kicks > 0:
            # Kicks need a local optimum: an ant's tour the clock left undescended would
            # make the first kick a whole descent (milliseconds on 1,000 stops, past a
            # small limit), so the best tour takes its turn.
            on_best = (params.kick_best and iteration % params.kick_best == 0) or not it_local
            if on_best and best_cost < it_cost:
                it_tour, it_cost = best_tour.copy(), best_cost
            done = 0
            while done < kicks:
                # Until a kick has been timed, only one: nothing says yet what one costs (the
                # first few after an ant's partial descent took 4 ms each on 1,000 stops).
                size = min(chunk if took["kick"] > 0.0 else 1, kicks - done)
                if out_of_time("kick", size):
                    break
                seed_k = int(rng.integers(2**31))
                it_cost = timed("kick", lambda: ls.kick(it_tour, size, segment, seed_k,
                                                        params.accept), size)
                done += size
                it_local = True
                # Larger chunks while they stay small beside the time left: each call
                # starts its acceptance walk again from the best tour it was given.
                if 64 * took["kick"] * chunk < remaining(stop):
                    chunk *= 2
        improved = it_cost < best_cost - 1e-12
        if improved:
            best_tour, best_cost, best_local = it_tour.copy(), it_cost, it_local
        if it_cost < lead_cost - 1e-12:
            lead_tour, lead_cost, stale = best_tour if improved else it_tour.copy(), it_cost, 0
        else:
            stale += 1
        history.append(best_cost)
        if observer is not None:
            observer(iteration, best_cost, best_tour)
        if stop(best_cost):
            break

        # MAX-MIN bounds from the leading tour's cost.
        tau_max = 1.0 / (params.rho * lead_cost) if lead_cost > 0 else 1.0
        tau_min = tau_max * (1.0 - exponent) / ((n / 2.0 - 1.0) * exponent)
        if iteration == 1 or stale >= params.restart_after:
            tau.fill(tau_max)  # first bounds known, or stagnation: restart the trails
            stale = 0
            continue
        # Eq. 3: evaporate; Eq. 4-5: deposit Q / Cost, by the iteration-best ant and,
        # every few iterations, the best-so-far one (the MAX-MIN choice of depositors).
        tau *= 1.0 - params.rho
        dep_tour, dep_cost = (lead_tour, lead_cost) if iteration % 5 == 0 else (it_tour, it_cost)
        nxt = np.roll(dep_tour, -1)
        tau[dep_tour, nxt] += params.q / max(dep_cost, 1e-12)
        if symmetric:
            tau[nxt, dep_tour] += params.q / max(dep_cost, 1e-12)
        np.clip(tau, tau_min, tau_max, out=tau)

    return Result(
        tour=_rotate_to_depot(best_tour),
        cost=float(tour_cost(best_tour, cost)),
        iterations=iteration,
        runtime=time.perf_counter() - start,
        history=history,
        phase=phase,
    )


def solve_ils(
    cost: np.ndarray,
    stop: StoppingCriterion,
    seed: int = 0,
    candidates: int = 12,
    kicks_per_round: int = -1,
    max_segment: int = -1,
    accept: float = 0.3,
    lin_kernighan: bool = True,
) -> Result:
    """The engine's local search alone, as iterated local search (no colony).

    Starts from a greedy nearest-neighbour tour; each round is ``kicks_per_round``
    kicks (default n), and ``stop`` is asked after every round. The baseline the
    colony must beat at equal time.
    """
    start = time.perf_counter()
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    n = cost.shape[0]
    if n <= 3:
        return _trivial(n, cost)
    rng = np.random.default_rng(seed)
    ls = LocalSearch(cost, candidates, lin_kernighan)
    greedy = np.ones((n, n))
    with np.errstate(divide="ignore"):
        eta = np.where(cost > 0, 1.0 / cost, 1e12)
    tour = construct_tours(greedy, eta**12, ls.cand, 1, int(rng.integers(2**31)))[0]
    best = ls.descend(tour)
    history, rounds = [best], 0
    kicks = n if kicks_per_round < 0 else kicks_per_round
    segment = kick_segment(n, max_segment, remaining(stop))
    while True:
        rounds += 1
        best = ls.kick(tour, kicks, segment, int(rng.integers(2**31)), accept)
        history.append(best)
        if stop(best):
            break
    return Result(_rotate_to_depot(tour), float(tour_cost(tour, cost)), rounds, time.perf_counter() - start, history)
