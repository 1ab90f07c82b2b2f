"""Tour sampling with the ACO rule (Eq. 2) in torch, and the CARL losses (Eq. 23).

Sampling is differentiable in the heuristic: each ant's tour log-probability is the
sum of the log transition probabilities it drew, with the pheromone uniform (as in
DeepACO's training), so the gradient reaches the network through eta alone.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def sample_tours(eta: Tensor, n_ants: int, beta: float, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """Draw closed tours from the depot (stop 0) with p_ij ∝ eta_ij^beta (Eq. 2, tau = 1).

    Returns tours (n_ants, n) int64 and their log-probabilities (n_ants,).
    """
    n = eta.shape[0]
    log_eta = beta * torch.log(eta.clamp_min(1e-20))
    visited = torch.zeros(n_ants, n, dtype=torch.bool)
    visited[:, 0] = True
    cur = torch.zeros(n_ants, dtype=torch.long)
    tours = [cur]
    logp = torch.zeros(n_ants)
    rows = torch.arange(n_ants)
    for _ in range(n - 1):
        logits = log_eta[cur].masked_fill(visited, float("-inf"))
        log_probs = torch.log_softmax(logits, dim=1)
        nxt = torch.multinomial(log_probs.detach().exp(), 1, generator=generator).squeeze(1)
        logp = logp + log_probs[rows, nxt]
        visited = visited.clone()
        visited[rows, nxt] = True
        tours.append(nxt)
        cur = nxt
    return torch.stack(tours, dim=1), logp


def tour_costs(tours: Tensor, cost: Tensor) -> Tensor:
    """Eq. 9 for each closed tour: (n_ants,)."""
    return cost[tours, torch.roll(tours, -1, dims=1)].sum(dim=1)


def carl_loss(costs: Tensor, logp: Tensor) -> Tensor:
    """Signed CARL: REINFORCE with the colony's mean as baseline.

    mean_i((Cost_i - Cost_avg) / Cost_avg * log p_i): the advantage keeps its sign, so
    ants cheaper than average are made likelier and dearer ones less likely; dividing
    by Cost_avg makes the step size independent of the instance's cost scale.
    """
    avg = costs.mean()
    return (((costs - avg) / avg.clamp_min(1e-12)).detach() * logp).mean()


def eq23_loss(costs: Tensor, logp: Tensor) -> Tensor:
    """Eq. 23 as printed: mean_i |Cost_i - Cost_avg| * ln(1 + p_i) / ln 2.

    |.| drops the sign of the advantage and p_i, a whole tour's probability, underflows
    for tours of more than a few stops, so the gradient is unsigned and vanishes.
    """
    avg = costs.mean()
    return ((costs - avg).abs().detach() * torch.log1p(torch.exp(logp)) / math.log(2.0)).mean()


LOSSES = {"carl": carl_loss, "eq23": eq23_loss}
