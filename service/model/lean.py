"""The network's forward pass on numpy and numba, for serving inside real-time budgets.

TorchScript runs :class:`service.model.network.NahacoNet` as some 200 small operators,
each a pass over an (E, 32) array with its own dispatch: 5-8 ms for 100 stops with the
12-layer v1 on this service's CPUs, a quarter of a 25 ms budget, for about 60 MFLOP. This
runtime reads the weights out of the verified TorchScript module (the store's artefact is
unchanged) and runs each layer as two matrix products and one fused pass over the legs:

- batch norm (eval mode) folds into the linear maps in front of it;
- a layer's four node maps are one (width, 4 width) product;
- the first MLP layer over ``[w, x_src, x_dst]`` is split into one product over the legs
  and two over the stops, gathered.

``sigmoid`` and ``silu`` use a rational tanh (Eigen's float approximation, within 3e-7
of tanh), and the kernels numpy's error model (no division-by-zero branch), so the fused
loops vectorise without a vector maths library. The store checks every model against its
TorchScript module on a probe (:func:`disagreement`) and serves it through TorchScript
where they differ.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np

from service.model.features import DYNAMIC_FEATURES, EDGE_FEATURES, NODE_FEATURES

_TANH_CLAMP = np.float32(7.90531110763549805)
_A = tuple(np.float32(a) for a in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05,
                                    5.12229709037114e-08, -8.60467152213735e-11, 2.00018790482477e-13,
                                    -2.76076847742355e-16))
_B = tuple(np.float32(b) for b in (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04,
                                    1.19825839466702e-06))
_HALF = np.float32(0.5)


@nb.njit(inline="always", fastmath=True, error_model="numpy", cache=True)
def _tanh(x):
    x = min(max(x, -_TANH_CLAMP), _TANH_CLAMP)
    x2 = x * x
    p = ((((((_A[6] * x2 + _A[5]) * x2 + _A[4]) * x2 + _A[3]) * x2 + _A[2]) * x2 + _A[1]) * x2 + _A[0]) * x
    q = ((_B[3] * x2 + _B[2]) * x2 + _B[1]) * x2 + _B[0]
    return p / q


@nb.njit(inline="always", fastmath=True, error_model="numpy", cache=True)
def _sigmoid(x):
    return _HALF + _HALF * _tanh(_HALF * x)


@nb.njit(inline="always", fastmath=True, error_model="numpy", cache=True)
def _silu(x):
    return x * _sigmoid(x)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _spatial(x, w, xv, node_b, ew, edge_b, dst, k):
    """One layer (Eq. 13-16) in place, batch norm folded into the weights, given its node
    maps ``xv + node_b`` = [x1 | x2 | x3 | x4] (n, 4 width) and edge map ``ew + edge_b``
    (E, width): the gated mean over each stop's k legs, then both residual updates. A
    leg's update reads only its own row and the node maps, so it overwrites its row."""
    n, width = x.shape
    inv_k = np.float32(1.0) / np.float32(k)
    agg = np.empty(width, np.float32)
    for i in range(n):
        agg[:] = 0.0
        for e in range(i * k, (i + 1) * k):
            j = dst[e]
            for c in range(width):
                agg[c] += _sigmoid(w[e, c]) * (xv[j, width + c] + node_b[width + c])
            for c in range(width):
                w[e, c] += _silu(ew[e, c] + edge_b[c] + xv[i, 2 * width + c] + xv[j, 3 * width + c]
                                 + node_b[2 * width + c] + node_b[3 * width + c])
        for c in range(width):
            x[i, c] += _silu(xv[i, c] + node_b[c] + agg[c] * inv_k)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _fusion(qs, qd, att, att_b, inv_two_sigma2, dst, k):
    """Eq. 17-20 before the squeeze: qd_i + sum_j a_ij qs_j over stop i's k legs, a the
    softmax of -|qs_i - qs_j|^2 / (2 sigma^2) + T_ij with T_ij = ``att`` + ``att_b``."""
    n, d = qs.shape
    o = np.empty((n, d), np.float32)
    logit = np.empty(k, np.float32)
    for i in range(n):
        top = -np.inf
        for m in range(k):
            j = dst[i * k + m]
            s = np.float32(0.0)
            for c in range(d):
                diff = qs[i, c] - qs[j, c]
                s += diff * diff
            logit[m] = att[i * k + m] + att_b - s * inv_two_sigma2
            top = max(top, logit[m])
        total = np.float32(0.0)
        for m in range(k):
            logit[m] = np.exp(logit[m] - top)
            total += logit[m]
        for c in range(d):
            o[i, c] = qd[i, c]
        for m in range(k):
            j = dst[i * k + m]
            a = logit[m] / total
            for c in range(d):
                o[i, c] += a * qs[j, c]
    return o


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _split_first(h, xs, xd, dst, k):
    """h (E, hidden) = silu(h + xs[src] + xd[dst]) in place: the first MLP layer over
    [w, x_src, x_dst] as one product over the legs (h) and two over the stops."""
    for i in range(xs.shape[0]):
        for e in range(i * k, (i + 1) * k):
            j = dst[e]
            for c in range(h.shape[1]):
                h[e, c] = _silu(h[e, c] + xs[i, c] + xd[j, c])


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _bias_silu(h, bias):
    for e in range(h.shape[0]):
        for c in range(h.shape[1]):
            h[e, c] = _silu(h[e, c] + bias[c])


def _linear_silu(a: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """silu(a weight + bias): the input embeddings (Eq. 11-12), the fusion's squeeze and the
    decoder's hidden layers. For the embeddings' few input columns a compiled loop had taken
    twice BLAS's product and a pass (edges of 500 stops into width 16: 319 -> 155 us)."""
    out = a @ weight
    _bias_silu(out, bias)
    return out


def _fold_norm(state: dict, prefix: str, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Eval-mode batch norm as y = s * x + t."""
    s = state[f"{prefix}.weight"] / np.sqrt(state[f"{prefix}.running_var"] + eps)
    return s, state[f"{prefix}.bias"] - s * state[f"{prefix}.running_mean"]


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


class LeanNet:
    """:class:`NahacoNet`'s forward pass from its weights (a state dict of numpy arrays)."""

    def __init__(self, state: dict[str, np.ndarray], eps: float = 1e-5):
        st = {k: np.asarray(v, dtype=np.float64) for k, v in state.items()}
        self.node_embed = (_f32(st["node_embed.weight"].T), _f32(st["node_embed.bias"]))
        self.edge_embed = (_f32(st["edge_embed.weight"].T), _f32(st["edge_embed.bias"]))
        node_w, node_b, edge_w, edge_b = [], [], [], []
        i = 0
        while f"layers.{i}.e.weight" in st:
            p = f"layers.{i}"
            sn, tn = _fold_norm(st, f"{p}.node_norm", eps)
            se, te = _fold_norm(st, f"{p}.edge_norm", eps)
            # node_norm(x1 + agg) = sn x1 + sn agg + tn with agg linear in x2: v1 and v2 scale
            # by sn and tn rides on x1's bias; edge_norm(e(w) + x3 + x4) likewise on e, v3, v4.
            scales = (sn, sn, se, se)
            node_w.append(np.concatenate([st[f"{p}.v{m + 1}.weight"].T * s for m, s in enumerate(scales)], axis=1))
            biases = [st[f"{p}.v{m + 1}.bias"] * s for m, s in enumerate(scales)]
            biases[0] = biases[0] + tn
            node_b.append(np.concatenate(biases))
            edge_w.append(st[f"{p}.e.weight"].T * se)
            edge_b.append(st[f"{p}.e.bias"] * se + te)
            i += 1
        self.layers = tuple(_f32(np.stack(a)) for a in (node_w, node_b, edge_w, edge_b))
        self.ws = _f32(st["fusion.ws.weight"].T)
        self.wd = _f32(st["fusion.wd.weight"].T)
        self.att_w = _f32(st["fusion.bias.weight"].T[:, 0])
        self.att_b = np.float32(st["fusion.bias.bias"][0])
        self.inv_two_sigma2 = np.float32(1.0 / (2.0 * np.exp(2.0 * st["fusion.log_sigma"][0])))
        self.squeeze = (_f32(st["fusion.squeeze.weight"].T), _f32(st["fusion.squeeze.bias"]))
        width = self.node_embed[0].shape[1]
        h0 = st["hidden.0.weight"].T  # (3 width, hidden): rows for w, x_src, x_dst
        self.h0 = (_f32(h0[:width]), _f32(h0[width:2 * width]), _f32(h0[2 * width:]), _f32(st["hidden.0.bias"]))
        hidden_w, hidden_b = [], []
        i = 1
        while f"hidden.{i}.weight" in st:
            hidden_w.append(st[f"hidden.{i}.weight"].T)
            hidden_b.append(st[f"hidden.{i}.bias"])
            i += 1
        hid = self.h0[0].shape[1]
        self.hidden = (_f32(np.stack(hidden_w)) if hidden_w else np.zeros((0, hid, hid), np.float32),
                       _f32(np.stack(hidden_b)) if hidden_b else np.zeros((0, hid), np.float32))
        self.out = (_f32(st["out.weight"][0]), np.float32(st["out.bias"][0]))
        # Its inputs' widths: node, edge and dynamic features (a fleet model reads more per stop).
        self.widths = (self.node_embed[0].shape[0], self.edge_embed[0].shape[0], self.wd.shape[0])

    def __call__(self, nodes: np.ndarray, edge_index: np.ndarray, edges: np.ndarray,
                 dynamic: np.ndarray) -> np.ndarray:
        """(E,) heuristic in (0, 1), as ``NahacoNet.forward`` on the same inputs (legs grouped
        by source stop, k per stop)."""
        n = nodes.shape[0]
        k = edge_index.shape[1] // n
        dst = np.ascontiguousarray(edge_index[1])
        x = _linear_silu(nodes, *self.node_embed)
        w = _linear_silu(edges, *self.edge_embed)
        for node_w, node_b, edge_w, edge_b in zip(*self.layers):
            _spatial(x, w, x @ node_w, node_b, w @ edge_w, edge_b, dst, k)
        o = _fusion(x @ self.ws, dynamic @ self.wd, w @ self.att_w, self.att_b, self.inv_two_sigma2, dst, k)
        x += _linear_silu(o, *self.squeeze)
        w_h, src_h, dst_h, b_h = self.h0
        h = w @ w_h
        _split_first(h, x @ src_h + b_h, x @ dst_h, dst, k)
        for weight, bias in zip(*self.hidden):
            h = _linear_silu(h, weight, bias)
        z = h @ self.out[0] + self.out[1]
        return (1.0 / (1.0 + np.exp(-z))).astype(np.float32)


Forward = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
AGREEMENT = 1e-4  # largest difference from TorchScript, per leg, for the lean runtime to serve
# What weights of another architecture raise: a missing weight, shapes that do not
# multiply, arrays of a rank the kernels were not written for.
UNKNOWN_NETWORK = (KeyError, IndexError, ValueError, nb.core.errors.NumbaError)


_ROUTE_WIDTHS = (len(NODE_FEATURES), len(EDGE_FEATURES), len(DYNAMIC_FEATURES))


def probe(k: int, n: int = 40, seed: int = 0, widths: tuple[int, int, int] = _ROUTE_WIDTHS,
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inputs in the features' layout (n stops, k legs each; ``widths`` node, edge and
    dynamic features) to compare two runtimes on."""
    rng = np.random.default_rng(seed)
    k = min(k, n - 1)
    dst = np.array([rng.choice(np.delete(np.arange(n), i), k, replace=False) for i in range(n)]).reshape(-1)
    edge_index = np.stack([np.repeat(np.arange(n), k), dst]).astype(np.int64)
    node_in, edge_in, dyn_in = widths
    return (rng.random((n, node_in), np.float32), edge_index, rng.random((n * k, edge_in), np.float32) * 2,
            rng.random((n, dyn_in), np.float32))


def disagreement(net: LeanNet, reference: Forward, k: int) -> float:
    """The largest difference between two runtimes' outputs on :func:`probe` inputs."""
    inputs = probe(k, widths=net.widths)
    return float(np.abs(net(*inputs).astype(np.float64) - reference(*inputs)).max())
