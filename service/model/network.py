"""The NAHACO network (Sec. 4.4): spatial GNN, static-dynamic fusion, decoding MLP.

Input layout (see :mod:`service.model.features`): n stops, and E = n*k candidate legs
grouped by source stop, k per stop, so per-stop neighbourhoods are a reshape to
(n, k, ...) rather than a scatter. Output: one heuristic value in (0, 1) per leg.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F


class SpatialLayer(nn.Module):
    """One refinement layer l of Eq. 13-16 (node and edge branches, residual)."""

    def __init__(self, width: int):
        super().__init__()
        # Eq. 13: four parallel node maps.
        self.v1 = nn.Linear(width, width)
        self.v2 = nn.Linear(width, width)
        self.v3 = nn.Linear(width, width)
        self.v4 = nn.Linear(width, width)
        self.e = nn.Linear(width, width)
        self.node_norm = nn.BatchNorm1d(width)
        self.edge_norm = nn.BatchNorm1d(width)

    def forward(self, x: Tensor, w: Tensor, src: Tensor, dst: Tensor, k: int) -> tuple[Tensor, Tensor]:
        n = x.shape[0]
        x1, x2, x3, x4 = self.v1(x), self.v2(x), self.v3(x), self.v4(x)
        # Eq. 14: edge-gated mean over each stop's k neighbours.
        agg = (torch.sigmoid(w) * x2[dst]).view(n, k, -1).mean(dim=1)
        # Eq. 15: node update; Eq. 16: edge update from both end stops.
        x_new = x + F.silu(self.node_norm(x1 + agg))
        w_new = w + F.silu(self.edge_norm(self.e(w) + x3[src] + x4[dst]))
        return x_new, w_new


class StaticDynamicFusion(nn.Module):
    """Eq. 17-20: RBF-kernel attention of static (GNN) over dynamic projections."""

    def __init__(self, width: int, dyn_in: int, att: int):
        super().__init__()
        self.ws = nn.Linear(width, att, bias=False)  # Eq. 17, W^s
        self.wd = nn.Linear(dyn_in, att, bias=False)  # Eq. 17, W^d
        self.bias = nn.Linear(width, 1)  # T_ij of Eq. 18, from the edge embedding
        self.log_sigma = nn.Parameter(torch.zeros(1))  # sigma of Eq. 18
        self.squeeze = nn.Linear(att, width)  # back to the model width

    def forward(self, h: Tensor, dyn: Tensor, w: Tensor, dst: Tensor, k: int) -> Tensor:
        n = h.shape[0]
        qs, qd = self.ws(h), self.wd(dyn)
        dist2 = ((qs.unsqueeze(1) - qs[dst].view(n, k, -1)) ** 2).sum(-1)  # (n, k)
        # Eq. 18-19 in log space: softmax of -|Qs_i - Qs_j|^2 / (2 sigma^2) + T_ij.
        logits = -dist2 / (2.0 * torch.exp(2.0 * self.log_sigma)) + self.bias(w).view(n, k)
        a = torch.softmax(logits, dim=1)
        o = qd + (a.unsqueeze(-1) * qs[dst].view(n, k, -1)).sum(dim=1)  # Eq. 20
        return h + F.silu(self.squeeze(o))


class NahacoNet(nn.Module):
    """Heuristic network: (nodes, edge_index, edge_attr, dynamic) -> (E,) in (0, 1)."""

    def __init__(
        self,
        node_in: int,
        edge_in: int,
        dyn_in: int,
        width: int = 32,
        layers: int = 12,
        att: int = 16,
        hidden: int = 32,
        mlp_layers: int = 3,
    ):
        super().__init__()
        self.node_embed = nn.Linear(node_in, width)  # Eq. 11
        self.edge_embed = nn.Linear(edge_in, width)  # Eq. 12
        self.layers = nn.ModuleList([SpatialLayer(width) for _ in range(layers)])
        self.fusion = StaticDynamicFusion(width, dyn_in, att)
        dims = [3 * width] + [hidden] * (mlp_layers - 1)
        self.hidden = nn.ModuleList([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:])])
        self.out = nn.Linear(dims[-1], 1)

    def forward(self, nodes: Tensor, edge_index: Tensor, edges: Tensor, dynamic: Tensor) -> Tensor:
        n = nodes.shape[0]
        k = edge_index.shape[1] // n
        src, dst = edge_index[0], edge_index[1]
        x = F.silu(self.node_embed(nodes))
        w = F.silu(self.edge_embed(edges))
        for layer in self.layers:
            x, w = layer(x, w, src, dst, k)
        x = self.fusion(x, dynamic, w, dst, k)
        h = torch.cat([w, x[src], x[dst]], dim=1)
        for lin in self.hidden:
            h = F.silu(lin(h))  # Eq. 21
        return torch.sigmoid(self.out(h)).squeeze(-1)  # Eq. 22
