"""Fast kernels of the graph network: the node states of ``nervenet.gnn_states`` (same
parameters, same values up to float rounding), computed in other layouts and loops.

Every choice here is a ``PerfConfig`` setting and changes speed only (``tests/test_perf.py``
holds each to ``models/nervenet.py``):

- ``layout``: node states as ``(..., N, H)`` ("batch") or ``(N, B, H)`` ("node", the batch
  flattened), where each per-type matmul and each adjacency product is a plain GEMM;
- ``message_passing``: "segment" (messages along each edge, segment sums per receiver),
  "dense" (per edge type, messages of every node, then one padded-adjacency matmul) or
  "senders" ("dense" over each edge type's sending nodes only);
- ``typed_matmul``: a per-type layer as "gather" (each row's weights gathered), "select" (one
  matmul against every type, each row keeping its own), "stack" (rows spread into a T-times
  wider input) or "group" (one matmul per type over its rows);
- ``weight_grad``: weight gradients as autodiff writes them ("dot") or "split" into chunks of
  rows summed afterwards (split-K, for GPUs);
- ``prop_loop``: the propagation steps as a Python loop ("unroll") or a ``lax.scan``;
- ``matmul_precision``: float32, or bfloat16 splits on tensor cores (``precision_of``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from nervenet_jax.graph import PaddedGraph
from nervenet_jax.models.layers import Matmul, Params
from nervenet_jax.models.nervenet import Core, directed, message_weights

MATMUL_PRECISIONS = {"float32": "highest", "bf16": "BF16_BF16_F32",
                     "bf16x3": "BF16_BF16_F32_X3", "bf16x6": "BF16_BF16_F32_X6"}
TYPED_MATMULS = ("gather", "select", "stack", "group")
WEIGHT_GRADS = ("dot", "split")
LAYOUTS = ("batch", "node")
MESSAGE_PASSING = ("segment", "dense", "senders")
PROP_LOOPS = ("scan", "unroll")


def precision_of(name: str, backend: str | None = None) -> str:
    """The ``jax.default_matmul_precision`` of a named precision. On a CPU every name gives
    float32 (XLA:CPU rejects the bf16 splits for some shapes), so a checkpoint trained under
    bf16x3 on a GPU evaluates in float32 there."""
    if name not in MATMUL_PRECISIONS:
        raise ValueError(f"unknown matmul precision {name!r}; choose one of "
                         f"{list(MATMUL_PRECISIONS)}")
    return MATMUL_PRECISIONS["float32" if (backend or jax.default_backend()) == "cpu" else name]


def _mm(x: jax.Array, w: jax.Array) -> jax.Array:
    """``x @ w``; for ``w: (N, in, out)``, ``x[n] @ w[n]`` over the leading axis of ``x``."""
    return jnp.matmul(x, w) if w.ndim == 2 else jnp.einsum("n...i,nio->n...o", x, w)


def split_chunks(rows: int, batch: int = 1, total: int = 256, min_rows: int = 256) -> int:
    """Chunks a weight gradient over ``rows`` rows is cut into: about ``total // batch``, each
    of at least ``min_rows`` rows, a divisor of ``rows`` (1 for small batches)."""
    c = max(1, min(total // max(batch, 1), rows // min_rows))
    while rows % c:
        c -= 1
    return c


@jax.custom_vjp
def split_matmul(x: jax.Array, w: jax.Array) -> jax.Array:
    """``_mm(x, w)`` whose weight gradient is a chunked (split-K) reduction over the rows."""
    return _mm(x, w)


def _split_fwd(x: jax.Array, w: jax.Array):
    return _mm(x, w), (x, w)


def _split_bwd(res: tuple[jax.Array, jax.Array], g: jax.Array):
    x, w = res
    dx = _mm(g, jnp.swapaxes(w, -1, -2))
    lead = w.shape[:-2]  # () or (N,)
    xr, gr = x.reshape(lead + (-1, x.shape[-1])), g.reshape(lead + (-1, g.shape[-1]))
    rows = xr.shape[-2]
    c = split_chunks(rows, int(np.prod(lead, dtype=int)))
    xr = xr.reshape(lead + (c, rows // c, xr.shape[-1]))
    gr = gr.reshape(lead + (c, rows // c, gr.shape[-1]))
    partial = jnp.einsum("...cri,...cro->...cio", xr, gr)
    # the barrier keeps XLA from folding the sum back into the matmul's contraction
    return dx, jnp.sum(jax.lax.optimization_barrier(partial), axis=-3).astype(w.dtype)


split_matmul.defvjp(_split_fwd, _split_bwd)


def matmul_for(weight_grad: str) -> Matmul:
    """``x @ w`` (``w: (in, out)`` or ``(N, in, out)`` over ``x``'s leading axis), its weight
    gradient computed as ``weight_grad`` says."""
    if weight_grad not in WEIGHT_GRADS:
        raise ValueError(f"unknown weight_grad {weight_grad!r}; choose one of "
                         f"{list(WEIGHT_GRADS)}")
    return split_matmul if weight_grad == "split" else _mm


def typed_dense(p: Params, x: jax.Array, types: jax.Array, perf, node_axis: int) -> jax.Array:
    """``x[n] @ w[types[n]] + b[types[n]]`` over the rows ``n`` (``x``'s axis ``node_axis``:
    -2 batch-major, 0 node-major) as ``perf.typed_matmul`` says."""
    impl = perf.typed_matmul
    if node_axis == 0 and x.ndim > 2 and impl in ("select", "stack"):
        return jnp.moveaxis(typed_dense(p, jnp.moveaxis(x, 0, -2), types, perf, -2), -2, 0)
    w, b = p["w"], p["b"][types]
    if node_axis == 0:
        b = b.reshape(b.shape[:1] + (1,) * (x.ndim - 2) + b.shape[1:])
    if impl == "gather":
        if node_axis == 0:
            return matmul_for(perf.weight_grad)(x, w[types]) + b
        return jnp.einsum("...ni,nio->...no", x, w[types]) + b
    if impl == "group":
        ids = np.asarray(types)
        rows = [np.flatnonzero(ids == t) for t in np.unique(ids)]
        parts = [jnp.matmul(jnp.take(x, r, axis=node_axis), w[ids[r[0]]]) for r in rows]
        order = np.argsort(np.concatenate(rows))
        return jnp.take(jnp.concatenate(parts, axis=node_axis), order, axis=node_axis) + b
    n_types, n_in, n_out = w.shape
    onehot = jax.nn.one_hot(types, n_types, dtype=x.dtype)  # (n, T)
    if impl == "select":
        y = jnp.matmul(x, jnp.moveaxis(w, 0, 1).reshape(n_in, n_types * n_out))
        y = y.reshape(x.shape[:-1] + (n_types, n_out))
        return jnp.sum(y * onehot[:, :, None], axis=-2) + b
    xs = (x[..., None, :] * onehot[:, :, None]).reshape(x.shape[:-1] + (n_types * n_in,))
    return jnp.matmul(xs, w.reshape(n_types * n_in, n_out)) + b


def _aggregator(g: PaddedGraph, net, perf):
    """``agg(weights, h)``: messages and their aggregation for node states in ``perf.layout``."""
    n, node_major = g.num_nodes, perf.layout == "node"
    mm = matmul_for(perf.weight_grad)
    ax = 0 if node_major else -2
    edge_mask = g.edge_mask.astype(jnp.float32)
    inv_degree = (1.0 / jnp.maximum(jax.ops.segment_sum(edge_mask, g.receivers, n), 1.0))
    inv_degree = inv_degree[:, None, None] if node_major else inv_degree[:, None]
    scale = (lambda a: a * inv_degree) if net.aggregation == "mean" else (lambda a: a)
    functions = g.message_type(directed(net), net.edge_types)

    if perf.message_passing in ("dense", "senders") and net.aggregation != "max":
        present = np.unique(functions[np.asarray(g.edge_mask)])
        adjacency = g.adjacency(directed(net), net.edge_types)[present]  # (T', R, S)
        senders, real = np.asarray(g.senders), np.asarray(g.edge_mask)
        if perf.message_passing == "senders":  # each type's messages from its senders only
            cols = [np.unique(senders[real & (functions == t)]) for t in present]
        else:
            cols = [np.arange(n)] * len(present)
        block = jnp.concatenate([adjacency[i][:, c] for i, c in enumerate(cols)], 1)

        def dense_agg(p: Params, h: jax.Array) -> jax.Array:
            w, b = p["w"][present], p["b"][present]
            msgs = [jnp.tanh(mm(jnp.take(h, c, axis=ax), w[i]) + b[i])
                    for i, c in enumerate(cols)]
            if node_major:  # (sum S_t, B, K) through one (R, sum S_t) matmul
                return scale(jnp.einsum("rs,s...k->r...k", block, jnp.concatenate(msgs, 0)))
            return scale(jnp.einsum("rs,...sk->...rk", block, jnp.concatenate(msgs, -2)))

        return dense_agg

    def segment_agg(p: Params, h: jax.Array) -> jax.Array:
        msgs = jnp.tanh(typed_dense(p, jnp.take(h, g.senders, axis=ax), functions, perf, ax))
        msgs = msgs if node_major else jnp.moveaxis(msgs, -2, 0)
        if net.aggregation == "max":
            msgs = jnp.where(g.edge_mask.reshape((-1,) + (1,) * (msgs.ndim - 1)), msgs, -jnp.inf)
            agg = jax.ops.segment_max(msgs, g.receivers, num_segments=n)
            agg = jnp.where(jnp.isfinite(agg), agg, 0.0)
        else:
            msgs = msgs * edge_mask.reshape((-1,) + (1,) * (msgs.ndim - 1))
            agg = jax.ops.segment_sum(msgs, g.receivers, num_segments=n)
        return scale(agg if node_major else jnp.moveaxis(agg, 0, -2))

    return segment_agg


def _gru(p: Params, x: jax.Array, h: jax.Array, types: jax.Array, perf, ax: int) -> jax.Array:
    xr, xz, xn = jnp.split(typed_dense(p["x"], x, types, perf, ax), 3, axis=-1)
    hr, hz, hn = jnp.split(typed_dense(p["h"], h, types, perf, ax), 3, axis=-1)
    r, z = jax.nn.sigmoid(xr + hr), jax.nn.sigmoid(xz + hz)
    return (1.0 - z) * jnp.tanh(xn + r * hn) + z * h


def make_core(perf) -> Core:
    """``core(p, g, obs, net) -> (..., N, hidden)``: ``nervenet.gnn_states`` computed as
    ``perf`` (a ``PerfConfig``) says."""

    def core(p: Params, g: PaddedGraph, obs: jax.Array, net) -> jax.Array:
        node_major = perf.layout == "node"
        ax = 0 if node_major else -2
        if node_major:
            x = jnp.moveaxis(obs.reshape(-1, obs.shape[-1])[:, g.obs_index], 1, 0)  # (N, B, k)
            x = x * g.obs_mask[:, None, :]
            col = (slice(None), None, None)
        else:
            x = obs[..., g.obs_index] * g.obs_mask
            col = (slice(None), None)
        node_mask = g.node_mask.astype(obs.dtype)[col]
        e = jnp.tanh(typed_dense(p["input"], x, g.node_type, perf, ax))
        kind = p["kind_embed"][g.node_kind][col[:-1]]
        h0 = jnp.concatenate([e, jnp.broadcast_to(kind, e.shape[:-1] + kind.shape[-1:])], -1)
        agg_fn, weights = _aggregator(g, net, perf), message_weights(p, net)

        def step(h: jax.Array, _: None) -> tuple[jax.Array, None]:
            agg = agg_fn(weights, h)
            if net.update == "gru":
                new = _gru(p["update"], agg, h, g.node_type, perf, ax)
            else:
                new = jnp.tanh(typed_dense(p["update"], jnp.concatenate([agg, h], -1),
                                           g.node_type, perf, ax))
            return new * node_mask, None

        h = h0 * node_mask
        if perf.prop_loop == "scan":
            h, _ = jax.lax.scan(step, h, None, length=net.prop_steps)
        else:
            for _ in range(net.prop_steps):
                h, _ = step(h, None)
        if node_major:  # back to (..., N, H) for the heads
            h = jnp.moveaxis(h, 0, 1).reshape(obs.shape[:-1] + h.shape[:1] + h.shape[-1:])
        return h

    return core
