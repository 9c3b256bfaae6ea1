"""Parameter-pytree building blocks: dense layers, MLPs, typed (per-type) layers, GRUs."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

Params = dict
Activation = Callable[[jax.Array], jax.Array]
PRECISION = jax.lax.Precision.HIGHEST  # TF32 matmuls have broken PPO elsewhere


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


def dense(p: Params, x: jax.Array) -> jax.Array:
    return jnp.matmul(x, p["w"], precision=PRECISION) + p["b"]


def typed_dense(p: Params, x: jax.Array, type_ids: jax.Array) -> jax.Array:
    """Per-row weights: ``x[..., n, :] @ w[type_ids[n]]`` for typed weights ``w: (T, in, out)``."""
    w, b = p["w"][type_ids], p["b"][type_ids]
    return jnp.einsum("...ni,nio->...no", x, w, precision=PRECISION) + b


def mlp_init(key: jax.Array, sizes: list[int], out_scale: float = 1.0,
             types: int | None = None) -> list[Params]:
    keys = jax.random.split(key, len(sizes) - 1)
    last = len(sizes) - 2
    return [dense_init(k, a, b, out_scale if i == last else 2 ** 0.5, types)
            for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:]))]


def mlp(layers: list[Params], x: jax.Array, act: Activation = jnp.tanh,
        type_ids: jax.Array | None = None) -> jax.Array:
    """Hidden layers with ``act``, linear last layer."""
    for i, p in enumerate(layers):
        x = dense(p, x) if type_ids is None else typed_dense(p, x, type_ids)
        if i < len(layers) - 1:
            x = act(x)
    return x


def gru_init(key: jax.Array, n_in: int, hidden: int, types: int) -> Params:
    k1, k2 = jax.random.split(key)
    return {"x": dense_init(k1, n_in, 3 * hidden, 1.0, types),
            "h": dense_init(k2, hidden, 3 * hidden, 1.0, types)}


def typed_gru(p: Params, x: jax.Array, h: jax.Array, type_ids: jax.Array) -> jax.Array:
    """A GRU cell with one set of weights per node type; input ``x``, state ``h``."""
    gx = typed_dense(p["x"], x, type_ids)
    gh = typed_dense(p["h"], h, type_ids)
    xr, xz, xn = jnp.split(gx, 3, axis=-1)
    hr, hz, hn = jnp.split(gh, 3, axis=-1)
    r = jax.nn.sigmoid(xr + hr)
    z = jax.nn.sigmoid(xz + hz)
    n = jnp.tanh(xn + r * hn)
    return (1.0 - z) * n + z * h
