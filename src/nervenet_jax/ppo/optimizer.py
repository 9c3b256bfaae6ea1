"""The optimiser of PPO: Adam behind a global-norm clip, with a learning rate the adaptive
schedules set from outside (``set_lr``)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import optax


class OptimizerState(NamedTuple):
    """Where the optimiser of a run stands: Adam's moments and step count (``opt_state``), and
    the learning rate and KL coefficient as the adaptive schedules left them."""

    opt_state: Any
    lr: jax.Array
    kl_coef: jax.Array


def make_optimizer(max_grad_norm: float, learning_rate: float) -> optax.GradientTransformation:
    """Clip by global norm, then Adam whose learning rate lives in its state."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm),
                       optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate))


def set_lr(opt_state: Any, lr: jax.Array) -> Any:
    """``opt_state`` of ``make_optimizer`` with Adam's learning rate set to ``lr``."""
    clip_state, adam_state = opt_state
    return (clip_state, adam_state._replace(hyperparams=dict(adam_state.hyperparams,
                                                             learning_rate=lr)))
