"""Running mean / variance of observations (parallel Welford), kept in the training state."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class RunningStats(NamedTuple):
    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_stats(size: int) -> RunningStats:
    return RunningStats(jnp.zeros(size), jnp.ones(size), jnp.zeros(()))


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """Merge a batch ``(..., size)`` into the running statistics."""
    x = batch.reshape(-1, batch.shape[-1])
    n = x.shape[0]
    b_mean = jnp.mean(x, axis=0)
    b_var = jnp.var(x, axis=0)
    total = stats.count + n
    delta = b_mean - stats.mean
    mean = stats.mean + delta * n / total
    m2 = stats.var * stats.count + b_var * n + delta ** 2 * stats.count * n / total
    return RunningStats(mean, m2 / total, total)


def pool_stats(stats: RunningStats, groups: np.ndarray) -> RunningStats:
    """Every entry given the statistics of its group (``groups``: a static group id per entry).

    The pooled mean and variance are those of the group's entries taken as one stream (the law
    of total variance); pooling after every ``update_stats`` keeps them exact.
    """
    groups = np.asarray(groups, np.int32)
    if groups.shape != stats.mean.shape:
        raise ValueError(f"groups has shape {groups.shape}; the statistics have {stats.mean.shape}")
    n = int(groups.max()) + 1
    count = jnp.asarray(np.maximum(np.bincount(groups, minlength=n), 1), stats.mean.dtype)
    mean = jax.ops.segment_sum(stats.mean, groups, n) / count
    spread = stats.var + (stats.mean - mean[groups]) ** 2
    var = jax.ops.segment_sum(spread, groups, n) / count
    return RunningStats(mean[groups], var[groups], stats.count)


def normalize(stats: RunningStats, obs: jax.Array, clip: float = 5.0) -> jax.Array:
    """``clip((obs - mean) / std, -clip, clip)``; constant entries map to 0."""
    std = jnp.sqrt(jnp.maximum(stats.var, 1e-8))
    return jnp.clip((obs - stats.mean) / std, -clip, clip)
