"""The fleet colony: MAX-MIN ACO (Eq. 2-5) over capacitated multi-route solutions.

Each iteration the ants build routes vehicle by vehicle on tau * eta^beta (Eq. 2), the
best of them descend by local search, and a simulated-annealing chain of ruin and
recreate steps carries the search on from the better of its own state and the
iteration's best ant (with ``resume_from_best``, from the best plan after its descent
too). The pheromone evaporates (Eq. 3) and the iteration-best or best-so-far plan
deposits Q / cost on its arcs (Eq. 4-5), as in the single-tour colony.
Knows nothing of warehouses or HTTP: it takes a :class:`FleetData` and a heuristic.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from service.aco.colony import _normalise_eta
from service.aco.matrix import best_k_into, sorted_columns
from service.aco.pool import RoutePool
from service.aco.route_search import (
    construct, drop_late_orders, insert_unserved, local_search, order_descent, ruin_recreate,
)
from service.aco.routes import (
    FleetData,
    Sol,
    clear,
    copy_sol,
    get_routes,
    new_scratch,
    new_sol,
    plan_cost,
    recount,
    set_routes,
    take,
)
from service.aco.stop import StoppingCriterion, count_work, cut_short, progress, remaining


@dataclass(frozen=True)
class FleetParams:
    """Fleet colony settings; defaults are the ones bench/fleet.py was run with."""

    n_ants: int = 4
    beta: float = 2.0  # exponent of eta in Eq. 2
    rho: float = 0.2  # evaporation, Eq. 3
    q: float = 1.0  # deposit constant, Eq. 5
    candidates: int = 12  # construction candidate lists
    neighbours: int = 20  # granular local-search neighbourhood
    # Transport orders near an order's pick that it may trade places with (order_swaps): on
    # the transport family's tuning seeds 1-6 at 5 s, 80 cost 1.5% less than 20 (11 of 12
    # plans cheaper), 40 between; each trade is screened in O(1).
    order_neighbours: int = 80
    local_search: bool = True
    ls_ants: int = 1  # best ants of each iteration that get local search
    chain: int = 3000  # ruin-and-recreate steps per iteration at least (run in timed chunks)
    ant_share: float = 0.1  # ... and more, so that the ants take at most this share of an iteration
    avg_removed: float = 10.0  # SISR c-bar: customers removed per step on average
    max_string: int = 10  # SISR L-max
    blink: float = 0.01  # SISR blink rate of recreate
    # SISR's split strings (alpha, beta): the share of ruined strings that keep a run of
    # their customers, and the chance that the kept run stops growing at each customer.
    # Plain strings only: 0.2 points worse on CVRPLIB X at 5 s, 0.2-0.3% on warehouse fleets.
    split_rate: float = 0.5
    split_depth: float = 0.01
    t_start: float = 1.5  # annealing temperature at the start, x the mean leg cost (0.6: 0.3 points worse on warehouse fleets)
    t_end: float = 0.01  # ... and at the end of the budget
    # The annealing goes on from the best plan whenever that is cheaper than its own. The
    # planner sets it where routes congest each other: there the search runs in short
    # phases, each on re-priced costs, and the flag cost 0.35% +- 0.19 less on warehouse
    # fleets (45 tuning pairs at 5 s). On one long search without congestion it bought
    # nothing: static warehouse costs +0.05% +- 0.15, CVRPLIB X +0.04% +- 0.12. See
    # bench/RESULTS.md, "The annealing resumes from the best plan".
    resume_from_best: bool = False
    p_best: float = 0.05
    restart_after: int = 30
    # The cheapest plan of the routes the annealing has held (a set-partitioning model over
    # a route pool, service.aco.pool), solved once a cooling is this far along its schedule;
    # the annealing goes on from it. The model may take this share of the search's time so far.
    route_pool: bool = True
    pool_at: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
    pool_share: float = 0.1
    pool_within: float = 0.02  # routes of plans this much (relative) above the best enter the model

    def __post_init__(self) -> None:
        if self.n_ants < 1:
            raise ValueError(f"n_ants must be >= 1, got {self.n_ants}")
        if not 0.0 < self.rho < 1.0:
            raise ValueError(f"rho must be in (0, 1), got {self.rho}")
        if self.candidates < 1 or self.neighbours < 1 or self.order_neighbours < 1:
            raise ValueError(f"candidates, neighbours and order_neighbours must be >= 1, got {self.candidates}, "
                             f"{self.neighbours}, {self.order_neighbours}")
        if not 0.0 < self.ant_share <= 1.0:
            raise ValueError(f"ant_share must be in (0, 1], got {self.ant_share}")
        if not 0.0 <= self.blink < 1.0:
            raise ValueError(f"blink must be in [0, 1), got {self.blink}")
        if not (0.0 <= self.split_rate <= 1.0 and 0.0 < self.split_depth <= 1.0):
            raise ValueError(f"split_rate must be in [0, 1] and split_depth in (0, 1], got "
                             f"{self.split_rate}, {self.split_depth}")
        if self.t_start < 0 or self.t_end < 0:
            raise ValueError("temperatures must be >= 0")


@dataclass(frozen=True)
class FleetResult:
    """Best plan found: customer places per vehicle, in visiting order."""

    routes: list[list[int]]
    unserved: list[int]
    cost: float  # the sum of the leg costs
    iterations: int
    runtime: float
    history: list[float] = field(default_factory=list)
    annealing: float = 0.0  # of runtime, the seconds the annealing chains ran


def _customer_lists(score: np.ndarray, custs: np.ndarray, k: int) -> np.ndarray:
    """(M, k) int32: per place the k customers of lowest score (self excluded; ties by
    their order in ``custs``), -1 padded where fewer have a finite score. One compiled pass
    per row: a stable argsort of each had taken 4 ms a list at 300 customers, two lists a
    phase of a fleet search."""
    k = max(1, min(k, len(custs)))
    out = np.full((score.shape[0], k), -1, np.int32)
    best_k_into(np.ascontiguousarray(score, dtype=np.float64), custs.astype(np.int64), 1.0, True, out, np.empty(k))
    return out


def _ordered(s: Sol) -> tuple[float, float]:
    return float(s.obj[0]), float(plan_cost(s))


def solve_fleet(
    data: FleetData,
    eta: np.ndarray | None,
    params: FleetParams,
    stop: StoppingCriterion,
    seed: int = 0,
    schedule: Callable[[], float] | None = None,
    observer: Callable[[int, float, Callable[[], tuple[list[list[int]], list[int]]]], None] | None = None,
    initial: list[list[int]] | None = None,
    timed_chain: bool = True,
) -> FleetResult:
    """Plan the customers of ``data`` over its vehicles.

    Parameters
    ----------
    data
        The problem (places, vehicles, capacities, flows); see :func:`make_data`.
    eta
        (M, M) heuristic of Eq. 2 over places (the network's); None: expert, 1 / cost.
    params
        Colony settings.
    stop
        Asked after every iteration.
    seed
        Seeds every random draw: the same seed and work budget give the same plan.
    schedule
        Progress in [0, 1] that sets the annealing temperature; default ``stop``'s own
        progress. Give an iteration count's progress
        to make a seeded plan independent of the machine's speed.
    observer
        Called after every iteration with (iteration, best cost, a function returning the
        best plan's routes and unserved customers): the plan is read only when asked for.
    initial
        A plan to start from (customer places per vehicle, every vehicle listed): the
        search's current and best plan before the first ants, as a warm start. It must
        keep every vehicle's capacity and distance limit.
    timed_chain
        Let the annealing chain grow with the ants' measured time (``params.ant_share``).
        False keeps it at ``params.chain`` steps, so that a seeded search bounded by
        iterations is the same on any machine.
    """
    schedule = schedule or (lambda: progress(stop))
    start = time.perf_counter()
    m = data.cost.shape[0]
    if eta is not None and eta.shape != (m, m):
        raise ValueError(f"eta must be ({m}, {m}), got {eta.shape}")
    custs = np.flatnonzero(data.priority > 0).astype(np.int32)
    if custs.size == 0:
        return FleetResult(get_routes(data, new_sol(data)), [], 0.0, 0.0, 0, time.perf_counter() - start)
    rng = np.random.default_rng(seed)

    eta_b = _normalise_eta(eta, params.beta, data.cost)
    cand = _customer_lists(-eta_b, custs, params.candidates)
    sym = data.cost + data.cost.T
    paired = bool(data.paired[0])
    # order_descent's relocations take any place; only its trades read the neighbours.
    nbr = _customer_lists(sym, custs, params.order_neighbours if paired else params.neighbours)
    adj = sorted_columns(sym, custs, True)  # each customer first in its own list

    descend = order_descent if paired else local_search  # the moves of local_search would part orders
    if data.soft[0] or data.chg_w[0] > 0:
        descend = _kept_if_better(descend, new_sol(data))
    ants = [new_sol(data) for _ in range(params.n_ants)]
    cur = new_sol(data, by_position=True)  # the annealing's
    best = new_sol(data)
    scratch = new_scratch(data)

    tau = np.ones((m, m))
    tau_max = tau_min = 1.0
    exponent = params.p_best ** (1.0 / max(2, len(custs)))
    history: list[float] = []
    have_best = False
    if initial is not None:
        if len(initial) != data.v_cap.shape[0]:
            raise ValueError(f"initial must list {data.v_cap.shape[0]} routes, got {len(initial)}")
        set_routes(data, best, initial)
        if paired:  # an order's pick left without its drop may have made a route late or full
            drop_late_orders(data, best)
        insert_unserved(data, best, scratch, custs)
        take(data, best, cur)
        have_best = True
    pool = RoutePool(data) if params.route_pool and params.local_search and params.chain > 0 else None
    marks = _Marks(params.pool_at)
    stale = iteration = 0
    pace = _Pace()
    t_descent = 0.0  # the best plan's last descent
    while True:
        iteration += 1
        # Eq. 2: ants build plans on tau * eta^beta; the best descend.
        t_ants = time.perf_counter()
        for ant in ants:
            clear(data, ant)
            construct(data, ant, scratch, tau, eta_b, cand, custs, int(rng.integers(2**31)))
            recount(data, ant)
            if paired:
                drop_late_orders(data, ant)
        ants.sort(key=_ordered)
        if params.local_search:
            for ant in ants[: params.ls_ants]:
                descend(data, ant, scratch, nbr, rng.permutation(custs).astype(np.int32), 50)
            ants.sort(key=_ordered)
        t_ants = time.perf_counter() - t_ants
        it_best = ants[0]
        if not have_best or _ordered(it_best) < _ordered(cur):
            take(data, it_best, cur)
        if not have_best or _ordered(it_best) < _ordered(best):
            copy_sol(it_best, best)
            have_best = True
        before = _ordered(best)
        if params.local_search and params.chain > 0:
            # After the first iterations the annealing's plan is far better than any ant's,
            # and an ant's local search from scratch costs as much as thousands of steps:
            # the chain grows so that the ants keep a bounded share of the time.
            steps = params.chain if not timed_chain else \
                max(params.chain, pace.steps_in(t_ants * (1.0 - params.ant_share) / params.ant_share))
            _anneal(data, cur, best, scratch, adj, custs, steps, params, schedule, stop, rng, pace, pool, timed_chain)
            t_descent = time.perf_counter()
            descend(data, best, scratch, nbr, rng.permutation(custs).astype(np.int32), 50)
            t_descent = time.perf_counter() - t_descent
            if pool is not None and marks.due(schedule()):
                # A search bounded by iterations solves its model to a bound on nodes instead
                # of a clock, so that its plan is the same on any machine.
                seconds = min(0.5 * remaining(stop), params.pool_share * (time.perf_counter() - pool.born)
                              - pool.spent) if timed_chain else np.inf
                if _from_pool(data, pool, best, custs, seconds, params.pool_within):
                    take(data, best, cur)
            if params.resume_from_best and _ordered(best) < _ordered(cur):
                take(data, best, cur)
        stale = 0 if _ordered(best) < before else stale + 1
        history.append(float(plan_cost(best)))
        if observer is not None:
            observer(iteration, float(plan_cost(best)), lambda: (
                get_routes(data, best), [int(x) for x in custs if best.route[x] < 0]))
        if stop(float(plan_cost(best))):
            if params.local_search and params.chain > 0 and cut_short(stop):
                # The time limit ended the search a round early, where another would overrun
                # it: the annealing, which keeps to the limit step by step, takes the rest
                # but the best plan's descent (a round of a 200 ms re-plan takes 50 ms).
                steps = pace.steps_in(remaining(stop) - t_descent)
                if steps > 0:
                    _anneal(data, cur, best, scratch, adj, custs, steps, params, schedule, stop, rng, pace, pool,
                            timed_chain)
                    descend(data, best, scratch, nbr, rng.permutation(custs).astype(np.int32), 50)
            break

        # MAX-MIN bounds (Eq. 3-5 with limits), from the best plan's cost.
        best_cost = float(plan_cost(best))
        tau_max = 1.0 / (params.rho * best_cost) if best_cost > 0 else 1.0
        tau_min = tau_max * (1.0 - exponent) / ((len(custs) / 2.0 - 1.0 + 1e-9) * exponent)
        if iteration == 1 or stale >= params.restart_after:
            tau.fill(tau_max)
            stale = 0
            continue
        tau *= 1.0 - params.rho
        dep = best if iteration % 5 == 0 else it_best
        _deposit(tau, data, dep, params.q / max(float(plan_cost(dep)), 1e-12))
        np.clip(tau, tau_min, tau_max, out=tau)

    routes = get_routes(data, best)
    unserved = [int(x) for x in custs if best.route[x] < 0]
    return FleetResult(
        routes=routes, unserved=unserved, cost=float(plan_cost(best)),
        iterations=iteration, runtime=time.perf_counter() - start, history=history,
        annealing=pace.seconds,
    )


def _kept_if_better(descend, save: Sol):
    """A descent whose result is kept only where the plan got no worse: the moves price
    their legs, not the lateness they push onto later stops (soft windows) nor the
    stops they take off their baseline vehicle or order (a change penalty)."""
    def guarded(data, s, scratch, nbr, order, rounds):
        copy_sol(s, save)
        descend(data, s, scratch, nbr, order, rounds)
        if _ordered(s) > _ordered(save):
            copy_sol(save, s)
    return guarded


# Wall time one chunk of the annealing chain may take: between chunks the stopping
# criterion's progress is read, so a chain never runs far past the time limit.
_CHUNK_SECONDS = 0.01
_FIXED_CHUNK = 512  # steps, where the chunks are not timed


class _Pace:
    """The measured time of one ruin-and-recreate step (the last chunk's)."""

    def __init__(self) -> None:
        self.step_time = 0.0
        self.seconds = 0.0  # all chunks'

    def steps_in(self, seconds: float) -> int:
        return int(seconds / self.step_time) if self.step_time > 0 else 0


class _Marks:
    """When the pool's plan is due: as the schedule passes each mark, again in every cooling."""

    def __init__(self, at: tuple[float, ...]) -> None:
        self.at, self.next, self.last = at, 0, 0.0

    def due(self, progress: float) -> bool:
        if progress < self.last:  # a new cooling
            self.next = 0
        self.last = progress
        passed = self.next
        while self.next < len(self.at) and progress >= self.at[self.next]:
            self.next += 1
        return self.next > passed


# A model is not worth starting with less time than this: its root LP alone took 40-60 ms
# at 1,000-2,500 routes.
_POOL_MIN_SECONDS = 0.02


def _from_pool(data: FleetData, pool: RoutePool, best: Sol, custs: np.ndarray, seconds: float,
               within: float) -> bool:
    """Replace ``best`` by the cheapest plan of pool routes where that is cheaper; whether
    it was. Only a plan that serves every customer is a partition of them."""
    if (best.route[custs] < 0).any() or seconds < _POOL_MIN_SECONDS:
        return False
    routes = get_routes(data, best)
    pool.add_routes(best, routes)
    plan = pool.best_plan(routes, seconds, within)
    if plan is None:
        return False
    trial = new_sol(data)
    set_routes(data, trial, plan)
    if _ordered(trial) >= _ordered(best):
        return False
    copy_sol(trial, best)
    return True


def _anneal(data, cur, best, scratch, adj, custs, chain: int, params: FleetParams, schedule, stop, rng,
            pace: _Pace, pool: RoutePool | None = None, timed: bool = True) -> None:
    """``chain`` ruin-and-recreate steps in timed chunks, cooling with progress; after each,
    ``pool`` takes the plan's routes.

    The chunks share one random stream and the temperature follows ``schedule``, so
    where the chunks fall changes nothing when the schedule counts iterations; but the
    pool's routes do, so a search that is not ``timed`` (bounded by iterations, the same
    on any machine) runs chunks of a fixed length."""
    legs_per_route = len(custs) + max(1, int((best.rlen > 0).sum()))
    mean_leg = max(float(plan_cost(best)), 1e-12) / legs_per_route
    t0, t1 = params.t_start * mean_leg, max(params.t_end * mean_leg, 1e-12)
    temperature = lambda f: t0 * (t1 / t0) ** min(1.0, f) if t0 > 0 else 0.0  # noqa: E731
    done, chunk, seed = 0, 16, int(rng.integers(2**31))
    while done < chain and progress(stop) < 1.0:
        frac = schedule()
        steps = min(chunk, chain - done)
        left = remaining(stop)
        if pace.step_time > 0 and left < np.inf:  # a chunk ends by the time limit, not up to a chunk past it
            steps = max(1, min(steps, pace.steps_in(left) + 1))
        t = time.perf_counter()
        temp = temperature(frac)  # constant within a chunk: chunks are short
        ruin_recreate(
            data, cur, best, scratch, adj, custs, steps, temp, temp, params.avg_removed,
            params.max_string, params.blink, seed, params.split_rate, params.split_depth,
        )
        seed = -1  # later chunks continue the stream
        took = time.perf_counter() - t
        pace.step_time = took / steps
        pace.seconds += took
        chunk = int(min(4096, max(8, _CHUNK_SECONDS / max(pace.step_time, 1e-7)))) if timed else _FIXED_CHUNK
        done += steps
        count_work(stop, steps)
        if pool is not None:
            pool.add(cur, float(plan_cost(best)))


def _deposit(tau: np.ndarray, data: FleetData, s: Sol, amount: float) -> None:
    """Eq. 4-5: Q / cost on every arc (between places) of the plan."""
    m = data.cost.shape[0]
    k = data.v_cap.shape[0]
    for r in range(k):
        if s.rlen[r] == 0:
            continue
        a = m + 2 * r
        while a != m + 2 * r + 1:
            b = int(s.succ[a])
            tau[data.loc[a], data.loc[b]] += amount
            a = b
