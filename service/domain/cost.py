"""The cost model (Eq. 7-10) as pure functions on arrays.

Every figure the service reports is computed by these functions, so each one can be
recomputed from the request alone. Shapes: ``n`` stops (depot first), ``E`` edges.
"""

from __future__ import annotations

import numpy as np

DEPOT_SIZE, DEPOT_WEIGHT, DEPOT_SPECIAL = 0.0, 0.0, 1.0


def manhattan_length(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 8: sum over the D=3 axes of |a_k - b_k|; ``a``, ``b`` are (..., 3)."""
    return np.abs(a - b).sum(axis=-1)


def edge_congestion(
    free_flow_time: np.ndarray, traffic: np.ndarray, capacity: np.ndarray, delta: float
) -> np.ndarray:
    """Eq. 10 per edge: con_e = t_e * delta * tc_e / cap_e."""
    return free_flow_time * delta * traffic / capacity


def pair_means(values: np.ndarray) -> np.ndarray:
    """(n,) -> (n, n): the mean of the two stops' values, as Eq. 7 combines attributes."""
    return 0.5 * (values[:, None] + values[None, :])


def pair_handling(distance, size_ij, weight_ij, special_ij, alpha: float, beta: float, gamma: float):
    """1 / H_ij of Eq. 7 from the leg's distance and its pair means of size, weight, special.

    Computed as the reciprocal directly so a zero-length leg costs 0, not 1/inf."""
    return (distance + alpha * size_ij + beta * weight_ij) / (gamma * special_ij)


def handling(
    distance: np.ndarray,
    size: np.ndarray,
    weight: np.ndarray,
    special: np.ndarray,
    alpha: float,
    beta: float,
    gamma: float,
) -> np.ndarray:
    """1 / H_ij of Eq. 7 for every pair: (d_ij + alpha*size_ij + beta*wt_ij) / (gamma * sc_ij).

    ``size``, ``weight``, ``special`` are per stop (n,); distance is (n, n). Terms that
    vanish (alpha or beta 0, every special 1) are skipped: on 1,000 stops each costs ms.
    """
    out = distance.copy()
    # Pair means added as two broadcasts each: no (n, n) temporary (32 MB at 2,000 stops).
    if alpha and size.any():
        out += (0.5 * alpha) * size[:, None]
        out += (0.5 * alpha) * size[None, :]
    if beta and weight.any():
        out += (0.5 * beta) * weight[:, None]
        out += (0.5 * beta) * weight[None, :]
    if (special != 1.0).any():
        denominator = pair_means(special)
        denominator *= gamma
        out /= denominator
    elif gamma != 1.0:
        out /= gamma
    return out


def met_traffic(own_traffic: np.ndarray, others: np.ndarray, kappa: float) -> np.ndarray:
    """Traffic one traversal meets: tc_e + kappa * (traversals of e by the other routes)."""
    return own_traffic + kappa * others


def expert_heuristic(cost: np.ndarray) -> np.ndarray:
    """Eq. 7: H_ij = 1 / handling_ij (infinite on zero-cost legs).

    The planner passes the whole Eq. 9 leg cost, so the colony's heuristic also sees
    the congestion of each leg; on congestion-free legs this is Eq. 7 exactly.
    """
    with np.errstate(divide="ignore"):
        return 1.0 / cost


def leg_cost(handling_cost: np.ndarray, congestion: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 9 per leg: 1/H_ij + Con_ij (into ``out``, which may be ``handling_cost``)."""
    return np.add(handling_cost, congestion, out=out)


def tour_cost(tour: np.ndarray, cost: np.ndarray) -> float:
    """Eq. 9 summed over a closed tour (depot -> stops -> depot)."""
    tour = np.asarray(tour)
    return float(cost[tour, np.roll(tour, -1)].sum())
