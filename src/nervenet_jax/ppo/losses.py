"""Generalised advantage estimation and the PPO loss of paper section 4.3."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from nervenet_jax.models import distribution


class LossConfig(NamedTuple):
    """Loss coefficients; fields may be traced scalars (vmapped hyperparameter sweeps)."""

    clip_eps: float | jax.Array = 0.2
    value_coef: float | jax.Array = 0.5
    entropy_coef: float | jax.Array = 0.0
    normalize_advantages: bool = True


def gae(rewards: jax.Array, values: jax.Array, next_values: jax.Array, terminated: jax.Array,
        done: jax.Array, gamma: float | jax.Array, lam: float | jax.Array
        ) -> tuple[jax.Array, jax.Array]:
    """Advantages and returns over a time-major rollout ``(T, ...)``.

    ``next_values[t]`` is the value of the observation reached by step t (before any reset):
    it is bootstrapped unless the step ``terminated``; ``done`` (terminated or truncated)
    cuts the advantage recursion at episode ends.
    """
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values

    def backward(carry: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        delta, d = x
        adv = delta + gamma * lam * (1.0 - d) * carry
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(deltas[0]), (deltas, done), reverse=True)
    return adv, adv + values


class Batch(NamedTuple):
    obs: jax.Array  # normalised
    action: jax.Array
    log_prob: jax.Array
    mean: jax.Array
    log_std: jax.Array
    advantage: jax.Array
    target: jax.Array


def ppo_loss(apply: Callable, params, batch: Batch, act_mask: jax.Array, kl_coef: jax.Array,
             cfg: LossConfig) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Clipped surrogate + value loss + KL(old || new) penalty - entropy bonus."""
    return ppo_objective(apply(params, batch.obs), batch, act_mask, kl_coef, cfg)


def multi_ppo_loss(apply: Callable, params, batch: Batch, act_mask: jax.Array,
                   kl_coef: jax.Array, cfg: LossConfig) -> tuple[jax.Array, dict[str, jax.Array]]:
    """The mean over bodies of each body's ``ppo_loss`` (advantages normalised per body), for
    a network of several bodies: ``batch`` leaves and ``act_mask`` have a leading axis of
    bodies. Its gradient is the mean of the bodies' gradients (paper appendix A.4)."""
    outputs = apply(params, batch.obs)
    totals, infos = jax.vmap(lambda o, b, m: ppo_objective(o, b, m, kl_coef, cfg))(
        outputs, batch, act_mask)
    return jnp.mean(totals), jax.tree_util.tree_map(jnp.mean, infos)


def ppo_objective(outputs: tuple[jax.Array, jax.Array, jax.Array], batch: Batch,
                  act_mask: jax.Array, kl_coef: jax.Array, cfg: LossConfig
                  ) -> tuple[jax.Array, dict[str, jax.Array]]:
    """``ppo_loss`` from the network's ``(mean, log_std, value)`` on ``batch.obs``."""
    mean, log_std, value = outputs
    logp = distribution.log_prob(batch.action, mean, log_std, act_mask)
    ratio = jnp.exp(logp - batch.log_prob)
    adv = batch.advantage
    if cfg.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
    policy_loss = -jnp.mean(surrogate)
    value_loss = 0.5 * jnp.mean(jnp.square(value - batch.target))
    ent = jnp.mean(distribution.entropy(log_std, act_mask))
    kl = jnp.mean(distribution.kl(batch.mean, batch.log_std, mean, log_std, act_mask))
    total = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * ent + kl_coef * kl
    clip_frac = jnp.mean((jnp.abs(ratio - 1.0) > cfg.clip_eps).astype(jnp.float32))
    return total, {"loss": total, "policy_loss": policy_loss, "value_loss": value_loss,
                   "entropy": ent, "kl": kl, "clip_fraction": clip_frac}
