"""PPO pieces: GAE, the clipped-surrogate / value / KL-penalty loss, running normalisation,
the optimiser."""

from nervenet_jax.ppo.losses import LossConfig, gae, ppo_loss
from nervenet_jax.ppo.normalizer import (
    RunningStats,
    init_stats,
    normalize,
    pool_stats,
    update_stats,
)
from nervenet_jax.ppo.optimizer import OptimizerState, make_optimizer, set_lr

__all__ = ["LossConfig", "OptimizerState", "RunningStats", "gae", "init_stats",
           "make_optimizer", "normalize", "pool_stats", "ppo_loss", "set_lr", "update_stats"]
