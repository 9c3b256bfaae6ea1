"""Parameter-pytree building blocks shared by every model: initialisers, dense layers, MLPs."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

Params = dict
# ``matmul(x, w)``: ``jnp.matmul``, or a kernel with the same values (``kernels.matmul_for``)
Matmul = Callable[[jax.Array, jax.Array], jax.Array]


class Network(NamedTuple):
    """An actor-critic: ``init(key) -> params``; ``apply(params, obs) -> (mean, log_std, v)``
    for normalised flat observations ``(..., observation_size)``; ``mean`` and ``log_std`` have
    the graph's (padded) action size, padded actions being zero. A network of several
    ``bodies`` takes and gives a leading axis of bodies."""

    init: Callable[[jax.Array], Params]
    apply: Callable[[Params, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]
    model: str
    uniform: bool = False  # the Random baseline: sample actions uniformly in [-1, 1]
    bodies: int = 0  # B > 0: one network for B bodies, ``apply`` over ``(B, ..., O)``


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


def mlp_init(key: jax.Array, sizes: list[int], out_scale: float = 1.0,
             types: int | None = None) -> list[Params]:
    """Layers ``sizes[0] -> ... -> sizes[-1]``: hidden ones scaled by sqrt(2), the last by
    ``out_scale``."""
    keys = jax.random.split(key, len(sizes) - 1)
    last = len(sizes) - 2
    return [dense_init(k, a, b, out_scale if i == last else 2 ** 0.5, types)
            for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:]))]


def mlp(layers: list[Params], x: jax.Array, matmul: Matmul = jnp.matmul) -> jax.Array:
    """tanh hidden layers, a linear last layer."""
    for i, p in enumerate(layers):
        x = matmul(x, p["w"]) + p["b"]
        if i < len(layers) - 1:
            x = jnp.tanh(x)
    return x


def gru_init(key: jax.Array, n_in: int, hidden: int, types: int) -> Params:
    """A GRU cell's input and state weights (gates r, z, n side by side), one set per type."""
    k1, k2 = jax.random.split(key)
    return {"x": dense_init(k1, n_in, 3 * hidden, 1.0, types),
            "h": dense_init(k2, hidden, 3 * hidden, 1.0, types)}
