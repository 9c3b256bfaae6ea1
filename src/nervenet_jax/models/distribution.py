"""The diagonal Gaussian policy head (padded actions masked out)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

LOG_2PI = 1.8378770664093453


def sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)


def log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array, mask: jax.Array) -> jax.Array:
    z = (x - mean) * jnp.exp(-log_std)
    per_dim = -0.5 * (z * z + LOG_2PI) - log_std
    return jnp.sum(per_dim * mask, axis=-1)


def entropy(log_std: jax.Array, mask: jax.Array) -> jax.Array:
    return jnp.sum((0.5 * (1.0 + LOG_2PI) + log_std) * mask, axis=-1)


def kl(mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array, log_std_q: jax.Array,
       mask: jax.Array) -> jax.Array:
    """KL(p || q) of diagonal Gaussians."""
    var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
    per_dim = log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5
    return jnp.sum(per_dim * mask, axis=-1)
