"""The PPO update of one iteration: epochs of shuffled minibatch steps of the clipped loss,
with the value warm-up (the policy held) and the decay of tied direction differences."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax

from nervenet_jax.models import Network
from nervenet_jax.ppo.losses import Batch, LossConfig, multi_ppo_loss, ppo_loss
from nervenet_jax.ppo.optimizer import set_lr


def in_value_warmup(cfg, iteration: jax.Array) -> jax.Array:
    """Whether ``iteration`` (counted from the start of this run) fits the value function alone."""
    return jnp.asarray(iteration) < cfg.ppo.value_warmup


def hold_policy(tree: dict[str, Any], hold: jax.Array) -> dict[str, Any]:
    """``tree`` (gradients or updates shaped like the parameters) with every entry outside the
    value function's (``tree["value"]``) zeroed where ``hold``."""
    return {k: v if k == "value" else jax.tree_util.tree_map(
        lambda x: jnp.where(hold, jnp.zeros_like(x), x), v) for k, v in tree.items()}


def decay_directions(params: dict[str, Any], rate: jax.Array) -> dict[str, Any]:
    """``params`` with every "tied" direction difference (the leaves under a ``message_delta``
    key, wherever a GNN sits in the tree) scaled by ``1 - rate``; other parameters untouched."""
    def scale(path: tuple, x: jax.Array) -> jax.Array:
        under = any(getattr(k, "key", None) == "message_delta" for k in path)
        return (1.0 - rate) * x if under else x

    return jax.tree_util.tree_map_with_path(scale, params)


def make_sgd(cfg, net: Network, act_mask: jax.Array,
             optimizer: optax.GradientTransformation,
             ) -> Callable[[Any, Batch, Any], tuple[Any, dict]]:
    """The PPO update of one iteration: ``update_epochs`` passes of shuffled minibatch steps.

    ``sgd(ts, batch, hyper)`` reads ``params``, ``opt_state``, ``key``, ``lr`` and ``kl_coef``
    of ``ts`` and returns it with new parameters, optimiser state and key, and the mean losses.
    For a network of several bodies the batch is ``(B, steps, ...)``: each minibatch takes the
    same share of every body's steps and the loss is ``multi_ppo_loss``.
    """
    loss = multi_ppo_loss if net.bodies else ppo_loss
    steps = cfg.steps_per_iteration

    def minibatches(x: jax.Array, perm: jax.Array) -> jax.Array:
        if not net.bodies:
            return x[perm].reshape((cfg.ppo.num_minibatches, -1) + x.shape[1:])
        x = x[:, perm].reshape((x.shape[0], cfg.ppo.num_minibatches, -1) + x.shape[2:])
        return jnp.swapaxes(x, 0, 1)

    def sgd(ts: Any, batch: Batch, hyper: Any) -> tuple[Any, dict]:
        warm = in_value_warmup(cfg, ts.iteration)
        loss_cfg = LossConfig(hyper.clip_eps, cfg.ppo.value_coef, hyper.entropy_coef,
                              cfg.ppo.normalize_advantages)
        grad_fn = jax.value_and_grad(
            lambda p, mb: loss(net.apply, p, mb, act_mask, ts.kl_coef, loss_cfg),
            has_aux=True)

        def epoch(carry, key):
            params, opt_state = carry
            with jax.named_scope("shuffle"):
                perm = jax.random.permutation(key, steps)
                shuffled = jax.tree_util.tree_map(lambda x: minibatches(x, perm), batch)

            def minibatch(carry, mb):
                params, opt_state = carry
                with jax.named_scope("loss_grad"):
                    (_, info), grads = grad_fn(params, mb)
                with jax.named_scope("optimizer"):
                    if cfg.ppo.value_warmup:  # no selects in the loop of runs without a warm-up
                        grads = hold_policy(grads, warm)
                    updates, opt_state = optimizer.update(grads, opt_state, params)
                    if cfg.ppo.value_warmup:
                        updates = hold_policy(updates, warm)
                    params = optax.apply_updates(params, updates)
                    if cfg.ppo.direction_decay:  # held with the policy during a value warm-up
                        rate = ts.lr * cfg.ppo.direction_decay
                        params = decay_directions(
                            params, jnp.where(warm, 0.0, rate) if cfg.ppo.value_warmup else rate)
                return (params, opt_state), info

            return jax.lax.scan(minibatch, (params, opt_state), shuffled)

        key, k_epochs = jax.random.split(ts.key)
        opt_state = set_lr(ts.opt_state, ts.lr)
        (params, opt_state), infos = jax.lax.scan(
            epoch, (ts.params, opt_state), jax.random.split(k_epochs, cfg.ppo.update_epochs))
        info = jax.tree_util.tree_map(jnp.mean, infos)
        last_kl = jnp.mean(infos["kl"][-1])
        return ts._replace(params=params, opt_state=opt_state, key=key), dict(info, kl=last_kl)

    return sgd
