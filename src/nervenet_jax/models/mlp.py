"""The MLP actor-critic of the flat observation (the paper's baseline) and the uniform-random
policy of the transfer tables."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from nervenet_jax.graph import PaddedGraph
from nervenet_jax.models.layers import Matmul, Network, Params, mlp, mlp_init


def make_mlp(g: PaddedGraph, hidden: tuple[int, ...] = (64, 64),
             matmul: Matmul = jnp.matmul) -> Network:
    """Policy and value MLPs of the flat observation; one log-std per action."""
    n_obs, n_act = g.observation_size, g.num_actions
    act_mask = g.act_mask.astype(jnp.float32)

    def init(key: jax.Array) -> Params:
        k_pi, k_v = jax.random.split(key)
        return {"policy": mlp_init(k_pi, [n_obs, *hidden, n_act], 0.01),
                "log_std": jnp.zeros(n_act),
                "value": mlp_init(k_v, [n_obs, *hidden, 1])}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        mean = mlp(p["policy"], obs, matmul) * act_mask
        log_std = jnp.broadcast_to(p["log_std"] * act_mask, mean.shape)
        return mean, log_std, mlp(p["value"], obs, matmul)[..., 0]

    return Network(init, apply, "mlp")


def make_random(g: PaddedGraph) -> Network:
    """Actions uniform in [-1, 1] (``Network.uniform``), a zero value."""
    n_act = g.num_actions

    def init(key: jax.Array) -> Params:
        return {"log_std": jnp.zeros(n_act)}

    def apply(p: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        shape = obs.shape[:-1] + (n_act,)
        return jnp.zeros(shape), jnp.broadcast_to(p["log_std"], shape), jnp.zeros(obs.shape[:-1])

    return Network(init, apply, "random", uniform=True)
