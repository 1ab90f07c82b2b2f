"""The routes a fleet search passes through, and the cheapest plan made of them.

The annealing visits thousands of plans; two plans of similar cost share most routes but
not all, and plans of two runs share only 73-90% of their arcs (bench/RESULTS.md). Which
customers share a route is what the last tenths of a percent hang on, and no single move
of the annealing changes many routes at once. So the pool keeps every distinct route the
annealing's plan has held (the cheapest order found for each set of customers), and a
set-partitioning model picks the cheapest plan that serves every customer exactly once
out of them: the route pool of Rochat and Taillard's adaptive memory, and the SP step of
Subramanian, Uchoa and Ochi's ILS-SP. HiGHS solves it, started from the search's best
plan, so its answer is never worse than that.

The model is exact wherever a route's cost and feasibility depend only on its vehicle's
class: vehicles alike (``FleetData.v_class``) with the same load on board at their start,
the same cost of staying empty (a vehicle under way drives to its end even so) and no
customer pinned to them. Each column costs its route less its class's empty route, and a
class offers at most as many routes as it has vehicles. Pure numerics: numpy and HiGHS.
"""

from __future__ import annotations

import time

import highspy
import numpy as np

from service.aco.routes import FleetData, Sol

# Routes the pool holds at most. A full pool drops the half seen in the worst plans: a 10 s
# search of 300-500 customers filled it (CVRPLIB X), with routes from its hot start that no
# model within 2% of the best takes.
MAX_ROUTES = 20_000
# Branch-and-bound nodes a model without a clock may take.
_NODES = 200


class RoutePool:
    """Distinct routes per vehicle class, each at the cheapest cost it was seen with."""

    def __init__(self, data: FleetData):
        m, k = data.cost.shape[0], data.v_cap.shape[0]
        starts, ends = data.loc[m::2], data.loc[m + 1 :: 2]
        empty = data.cost[starts, ends]
        pinned = np.zeros(k, bool)
        pinned[data.pin[data.pin >= 0]] = True
        keys = [(int(data.v_class[r]), *data.v_load0[r].tolist(), float(empty[r]), r if pinned[r] else -1)
                for r in range(k)]
        _, cls = np.unique(np.array(keys, dtype=np.float64), axis=0, return_inverse=True)
        self.cls = cls.astype(np.int64).reshape(-1)  # (K,) the pool's class of each vehicle
        self.n_cls = int(self.cls.max()) + 1
        self.empty = np.zeros(self.n_cls)
        self.empty[self.cls] = empty
        self.size = np.bincount(self.cls, minlength=self.n_cls)  # vehicles per class
        self.custs = np.flatnonzero(data.priority > 0)
        # A route's key: its class and a sum of random 64-bit words over its customers
        # (Zobrist hashing), so a set of customers is looked up without sorting it.
        self._word = np.random.default_rng(0x5EED).integers(1, 2**63, size=m, dtype=np.int64).view(np.uint64)
        self._col: dict[tuple[int, int], int] = {}
        self.cost: list[float] = []
        # How far above the best plan then (relative) the cheapest plan each route was seen in was.
        self.excess: list[float] = []
        self.routes: list[np.ndarray] = []
        self.route_cls: list[int] = []
        self._seen = np.full(k, np.nan)  # each vehicle's route cost when last looked at
        self.born = time.perf_counter()
        self.spent = 0.0  # seconds the models took

    def __len__(self) -> int:
        return len(self.cost)

    def add(self, s: Sol, best: float) -> None:
        """The routes of ``s``, an annealing solution (one that keeps its routes by position),
        that changed since the last look; ``best`` is the best plan's cost."""
        changed = np.flatnonzero((s.rlen > 0) & (s.rcost != self._seen))
        self._seen[:] = s.rcost
        if changed.size == 0:
            return
        excess = float(s.rcost.sum()) / best - 1.0 if best > 0 else 0.0
        n = s.rlen[changed]
        held = np.arange(s.at.shape[1]) <= n[:, None]
        held[:, 0] = False
        words = np.where(held, self._word[s.at_loc[changed]], np.uint64(0)).sum(axis=1)
        for i, r in enumerate(changed):
            self._put(int(self.cls[r]), int(words[i]), s.at[r, 1 : n[i] + 1], float(s.rcost[r]), excess)

    def add_routes(self, s: Sol, routes: list[list[int]], excess: float = 0.0) -> None:
        """The routes of a plan given as lists (``s`` holds it, for the route costs), seen
        ``excess`` above the best plan: by default the best plan itself."""
        for r, stops in enumerate(routes):
            if stops:
                a = np.asarray(stops, np.int32)
                self._put(int(self.cls[r]), self._key(a), a, float(s.rcost[r]), excess)

    def _key(self, stops: np.ndarray) -> int:
        return int(self._word[stops].sum())

    def _put(self, c: int, word: int, stops: np.ndarray, cost: float, excess: float) -> None:
        key = (c, word)
        j = self._col.get(key)
        if j is None:
            if len(self.cost) >= MAX_ROUTES:
                self._drop_worst_half()
            self._col[key] = len(self.cost)
            self.cost.append(cost)
            self.excess.append(excess)
            self.routes.append(stops.copy())
            self.route_cls.append(c)
        else:
            if cost < self.cost[j] - 1e-9 * max(1.0, abs(cost)):
                self.cost[j] = cost
                self.routes[j] = stops.copy()
            self.excess[j] = min(self.excess[j], excess)

    def _drop_worst_half(self) -> None:
        keep = np.sort(np.argsort(np.asarray(self.excess), kind="stable")[: len(self.excess) // 2])
        self.cost = [self.cost[j] for j in keep]
        self.excess = [self.excess[j] for j in keep]
        self.routes = [self.routes[j] for j in keep]
        self.route_cls = [self.route_cls[j] for j in keep]
        self._col = {(c, self._key(stops)): i for i, (c, stops) in enumerate(zip(self.route_cls, self.routes))}

    def best_plan(self, incumbent: list[list[int]], seconds: float, within: float) -> list[list[int]] | None:
        """The cheapest plan of pool routes that serves every customer once, as routes per
        vehicle, where it is cheaper than ``incumbent`` (whose routes must be in the pool
        and serve every customer); None where it is not or ``seconds`` ran out first.
        ``seconds`` inf: no clock, but a bound on the branch-and-bound nodes instead, so
        that a search bounded by iterations makes the same plan on any machine.

        Only routes seen in a plan at most ``within`` (relative) above the best plan then
        enter the model: a whole pool of 1,000-3,000 warehouse routes took 0.3-4 s to
        solve, the routes within 2% 0.01-0.2 s (bench/RESULTS.md)."""
        # Each vehicle's incumbent route as a column (-1: it has none).
        held = [self._col.get((int(self.cls[r]), self._key(np.asarray(stops)))) if stops else -1
                for r, stops in enumerate(incumbent)]
        if None in held:  # an incumbent's route the pool no longer holds (it never is, in solve_fleet)
            return None
        inc = [j for j in held if j >= 0]
        cols = np.union1d(np.flatnonzero(np.asarray(self.excess) <= within), inc)
        n_c, n_r = len(self.custs), len(cols)
        row = np.full(self.custs.max() + 1, -1, np.int64)
        row[self.custs] = np.arange(n_c)
        route_cls = np.asarray(self.route_cls)[cols]
        lengths = np.fromiter((len(self.routes[j]) for j in cols), np.int64, n_r)
        index = np.empty(int(lengths.sum()) + n_r, np.int32)
        start = np.zeros(n_r + 1, np.int32)
        start[1:] = np.cumsum(lengths + 1)
        for i, j in enumerate(cols):
            stops = self.routes[j]
            index[start[i] : start[i + 1] - 1] = row[stops]
            index[start[i + 1] - 1] = n_c + route_cls[i]
        cost = np.asarray(self.cost)[cols] - self.empty[route_cls]

        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n_r, n_c + self.n_cls
        lp.col_cost_ = cost
        lp.col_lower_, lp.col_upper_ = np.zeros(n_r), np.ones(n_r)
        lp.row_lower_ = np.concatenate([np.ones(n_c), np.zeros(self.n_cls)])
        lp.row_upper_ = np.concatenate([np.ones(n_c), self.size.astype(np.float64)])
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_ = start, index
        lp.a_matrix_.value_ = np.ones(len(index))
        lp.integrality_ = [highspy.HighsVarType.kInteger] * n_r
        h = highspy.Highs()
        options = [("output_flag", False), ("threads", 1), ("mip_rel_gap", 1e-5),
                   # Presolve took 1.4 s of a 1.5 s solve on these models: their rows overlap
                   # so much that its dominance checks cost more than the search.
                   ("presolve", "off")]
        options.append(("time_limit", max(seconds, 1e-3)) if np.isfinite(seconds) else ("mip_max_nodes", _NODES))
        for option, value in options:
            h.setOptionValue(option, value)
        h.passModel(lp)
        x0 = np.isin(cols, inc).astype(np.float64)
        start_sol = highspy.HighsSolution()
        start_sol.col_value = x0.tolist()
        start_sol.value_valid = True
        h.setSolution(start_sol)
        began = time.perf_counter()
        h.run()
        self.spent += time.perf_counter() - began
        if h.getInfo().primal_solution_status != 2:  # kSolutionStatusFeasible
            return None
        x = np.asarray(h.getSolution().col_value)
        if float(cost @ x) >= float(cost @ x0) - 1e-9 * max(1.0, abs(float(cost @ x0))):
            return None
        # Each chosen route on a vehicle of its class; a vehicle whose route was chosen
        # again keeps it (so a plan's vehicles change no more than they must).
        chosen = set(cols[x > 0.5].tolist())
        out: list[list[int]] = [[] for _ in self.cls]
        free: dict[int, list[int]] = {}
        for r, j in enumerate(held):
            if j in chosen:
                out[r] = self.routes[j].tolist()
                chosen.discard(j)
            else:
                free.setdefault(int(self.cls[r]), []).append(r)
        for j in sorted(chosen):
            out[free[self.route_cls[j]].pop(0)] = self.routes[j].tolist()
        return out
