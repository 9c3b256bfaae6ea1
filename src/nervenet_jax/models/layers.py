"""Parameter-pytree building blocks: dense layers, MLPs, typed (per-type) layers, GRUs."""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

Params = dict
Activation = Callable[[jax.Array], jax.Array]
# Named matmul precisions (``GNNSpec.matmul_precision``) and the dot algorithm each asks for.
# float32 is the default: TF32 matmuls have broken PPO elsewhere. bf16x3 / bf16x6 split each
# float32 operand into 3 / 6 bfloat16 products on tensor cores (about 16 / 24 mantissa bits);
# bf16 rounds each operand to one bfloat16 (8 bits, float32 accumulation), a speed probe whose
# effect on PPO has not been measured.
MATMUL_PRECISIONS = {
    "float32": "highest",
    "bf16": "BF16_BF16_F32",
    "bf16x3": "BF16_BF16_F32_X3",
    "bf16x6": "BF16_BF16_F32_X6",
}
PRECISION = MATMUL_PRECISIONS["float32"]
# How a typed layer (one weight matrix per node or edge type) is computed; all give the same
# values up to rounding, at different speeds (``experiments/profile_update.py`` compares them):
# "gather" gathers each row's weights and runs one small matmul per row (a batched matmul over
# rows); "select" runs one matmul against every type's weights and keeps each row's own type;
# "stack" spreads each row's input into its type's block of a T-times-wider input and runs one
# matmul against the stacked weights; "group" runs one plain matmul per type over the rows of
# that type (the type ids are the graph's constants) and puts the rows back in order.
TYPED_MATMULS = ("gather", "select", "stack", "group")
# How a matmul's weight gradient is computed. "dot": as autodiff writes it, one matmul that
# contracts over every row of the batch (tens of thousands to millions of rows against a
# 64 x 64 output: a few output tiles, so a GPU runs it on a handful of its cores); "split":
# the rows cut into equal chunks, one batched matmul over the chunks, then a sum of the
# partial gradients (the split-K of GEMM libraries, done by hand). Same values up to rounding.
WEIGHT_GRADS = ("dot", "split")


def dot_precision(name: str) -> str:
    """The ``precision=`` argument for the named matmul precision (``ValueError`` if unknown).

    On a CPU every name gives float32: XLA:CPU computes the bf16 splits in float32 where it
    accepts them and rejects them for some shapes, so a checkpoint trained under bf16x3 on a
    GPU evaluates on a CPU in float32.
    """
    if name not in MATMUL_PRECISIONS:
        raise ValueError(f"unknown matmul precision {name!r}; choose one of "
                         f"{list(MATMUL_PRECISIONS)}")
    return MATMUL_PRECISIONS["float32" if jax.default_backend() == "cpu" else name]


def dense_init(key: jax.Array, n_in: int, n_out: int, scale: float = 1.0,
               types: int | None = None) -> Params:
    """Weights ~ N(0, scale^2 / n_in) (one set per type when ``types`` is given).

    Not orthogonal: a batched QR under ``vmap`` over seeds deadlocks jaxlib's CPU LAPACK
    thread pool (seen with jax 0.10.2), and seed sweeps vmap the initialisation.
    """
    init = jax.nn.initializers.variance_scaling(scale ** 2, "fan_in", "normal")
    if types is None:
        return {"w": init(key, (n_in, n_out)), "b": jnp.zeros(n_out)}
    keys = jax.random.split(key, types)
    return {"w": jnp.stack([init(k, (n_in, n_out)) for k in keys]),
            "b": jnp.zeros((types, n_out))}


def _matmul(x: jax.Array, w: jax.Array, precision: str) -> jax.Array:
    """``x @ w`` for ``w: (in, out)``; for ``w: (N, in, out)``, ``x[n] @ w[n]`` over the
    leading axis of ``x: (N, ..., in)``."""
    if w.ndim == 2:
        return jnp.matmul(x, w, precision=precision)
    return jnp.einsum("n...i,nio->n...o", x, w, precision=precision)


def split_chunks(rows: int, batch: int = 1, total: int = 256, min_rows: int = 256) -> int:
    """How many equal chunks a weight gradient over ``rows`` rows is cut into: about
    ``total // batch`` (``batch`` weight matrices computed side by side), each of at least
    ``min_rows`` rows, and a divisor of ``rows`` (1 for small batches)."""
    c = max(1, min(total // max(batch, 1), rows // min_rows))
    while rows % c:
        c -= 1
    return c


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def split_matmul(x: jax.Array, w: jax.Array, precision: str = PRECISION) -> jax.Array:
    """``_matmul(x, w)`` whose weight gradient is a chunked (split-K) reduction over the rows."""
    return _matmul(x, w, precision)


def _split_fwd(x: jax.Array, w: jax.Array, precision: str):
    return _matmul(x, w, precision), (x, w)


def _split_bwd(precision: str, res: tuple[jax.Array, jax.Array], g: jax.Array):
    x, w = res
    dx = _matmul(g, jnp.swapaxes(w, -1, -2), precision)
    lead = w.shape[:-2]  # () or (N,)
    xr = x.reshape(lead + (-1, x.shape[-1]))
    gr = g.reshape(lead + (-1, g.shape[-1]))
    rows = xr.shape[-2]
    c = split_chunks(rows, int(np.prod(lead, dtype=int)))
    xr = xr.reshape(lead + (c, rows // c, xr.shape[-1]))
    gr = gr.reshape(lead + (c, rows // c, gr.shape[-1]))
    partial = jnp.einsum("...cri,...cro->...cio", xr, gr, precision=precision)
    # the barrier keeps XLA from folding the sum back into the matmul's contraction
    dw = jnp.sum(jax.lax.optimization_barrier(partial), axis=-3)
    return dx, dw.astype(w.dtype)


split_matmul.defvjp(_split_fwd, _split_bwd)


def matmul(x: jax.Array, w: jax.Array, precision: str = PRECISION,
           weight_grad: str = "dot") -> jax.Array:
    """``x @ w`` (``w: (in, out)``) or, for ``w: (N, in, out)``, ``x[n] @ w[n]`` over the
    leading axis of ``x``, with the weight gradient computed as ``weight_grad`` says (one of
    ``WEIGHT_GRADS``)."""
    if weight_grad == "split":
        return split_matmul(x, w, precision)
    if weight_grad != "dot":
        raise ValueError(f"unknown weight_grad {weight_grad!r}; choose one of "
                         f"{list(WEIGHT_GRADS)}")
    return _matmul(x, w, precision)


def dense(p: Params, x: jax.Array, precision: str = PRECISION,
          weight_grad: str = "dot") -> jax.Array:
    return matmul(x, p["w"], precision, weight_grad) + p["b"]


def typed_dense(p: Params, x: jax.Array, type_ids: jax.Array, precision: str = PRECISION,
                impl: str = "gather", node_axis: int = -2, weight_grad: str = "dot"
                ) -> jax.Array:
    """Per-row weights: ``x[n] @ w[type_ids[n]]`` for typed weights ``w: (T, in, out)``.

    The rows ``n`` are ``x``'s axis ``node_axis``: -2 (``(..., N, in)``, batch-major) or 0
    (``(N, ..., in)``, node-major, where each row's matmul needs no transpose). ``impl`` is one
    of ``TYPED_MATMULS``; ``weight_grad`` applies to the node-major ``gather`` (the one whose
    weight gradient is a plain reduction over the batch).
    """
    if node_axis not in (0, -2):
        raise ValueError(f"node_axis must be 0 or -2, got {node_axis}")
    if node_axis == 0 and x.ndim > 2 and impl in ("select", "stack"):
        y = typed_dense(p, jnp.moveaxis(x, 0, -2), type_ids, precision, impl)
        return jnp.moveaxis(y, -2, 0)
    w, b = p["w"], p["b"][type_ids]
    if node_axis == 0:
        b = b.reshape(b.shape[:1] + (1,) * (x.ndim - 2) + b.shape[1:])
    if impl == "gather":
        if node_axis == 0:
            return matmul(x, w[type_ids], precision, weight_grad) + b
        return jnp.einsum("...ni,nio->...no", x, w[type_ids], precision=precision) + b
    if impl == "group":
        return _grouped_matmul(x, w, type_ids, precision, node_axis) + b
    types, n_in, n_out = w.shape
    onehot = jax.nn.one_hot(type_ids, types, dtype=x.dtype)  # (n, T)
    if impl == "select":
        y = jnp.matmul(x, jnp.moveaxis(w, 0, 1).reshape(n_in, types * n_out), precision=precision)
        y = y.reshape(x.shape[:-1] + (types, n_out))
        return jnp.sum(y * onehot[:, :, None], axis=-2) + b
    if impl == "stack":
        xs = (x[..., None, :] * onehot[:, :, None]).reshape(x.shape[:-1] + (types * n_in,))
        return jnp.matmul(xs, w.reshape(types * n_in, n_out), precision=precision) + b
    raise ValueError(f"unknown typed matmul {impl!r}; choose one of {list(TYPED_MATMULS)}")


def _grouped_matmul(x: jax.Array, w: jax.Array, type_ids: jax.Array, precision: str,
                    node_axis: int) -> jax.Array:
    """``x[n] @ w[type_ids[n]]``: one matmul per type over its rows (axis ``node_axis``)."""
    try:
        ids = np.asarray(type_ids)
    except jax.errors.TracerArrayConversionError as err:
        raise ValueError("typed_matmul='group' needs the type ids as constants (a graph closed "
                         "over by the network); use 'gather' for traced type ids") from err
    types = np.unique(ids)
    rows = [np.flatnonzero(ids == t) for t in types]
    parts = [jnp.matmul(jnp.take(x, r, axis=node_axis), w[t], precision=precision)
             for t, r in zip(types, rows, strict=True)]
    order = np.argsort(np.concatenate(rows))
    return jnp.take(jnp.concatenate(parts, axis=node_axis), order, axis=node_axis)


def mlp_init(key: jax.Array, sizes: list[int], out_scale: float = 1.0,
             types: int | None = None) -> list[Params]:
    keys = jax.random.split(key, len(sizes) - 1)
    last = len(sizes) - 2
    return [dense_init(k, a, b, out_scale if i == last else 2 ** 0.5, types)
            for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:]))]


def mlp(layers: list[Params], x: jax.Array, act: Activation = jnp.tanh,
        type_ids: jax.Array | None = None, precision: str = PRECISION,
        impl: str = "gather", node_axis: int = -2, weight_grad: str = "dot") -> jax.Array:
    """Hidden layers with ``act``, linear last layer (typed layers when ``type_ids`` is given)."""
    for i, p in enumerate(layers):
        x = dense(p, x, precision, weight_grad) if type_ids is None else \
            typed_dense(p, x, type_ids, precision, impl, node_axis, weight_grad)
        if i < len(layers) - 1:
            x = act(x)
    return x


def gru_init(key: jax.Array, n_in: int, hidden: int, types: int) -> Params:
    k1, k2 = jax.random.split(key)
    return {"x": dense_init(k1, n_in, 3 * hidden, 1.0, types),
            "h": dense_init(k2, hidden, 3 * hidden, 1.0, types)}


def typed_gru(p: Params, x: jax.Array, h: jax.Array, type_ids: jax.Array,
              precision: str = PRECISION, impl: str = "gather", node_axis: int = -2,
              weight_grad: str = "dot") -> jax.Array:
    """A GRU cell with one set of weights per node type; input ``x``, state ``h``."""
    gx = typed_dense(p["x"], x, type_ids, precision, impl, node_axis, weight_grad)
    gh = typed_dense(p["h"], h, type_ids, precision, impl, node_axis, weight_grad)
    xr, xz, xn = jnp.split(gx, 3, axis=-1)
    hr, hz, hn = jnp.split(gh, 3, axis=-1)
    r = jax.nn.sigmoid(xr + hr)
    z = jax.nn.sigmoid(xz + hz)
    n = jnp.tanh(xn + r * hn)
    return (1.0 - z) * n + z * h
