"""PPO pieces: GAE, the clipped-surrogate / value / KL-penalty loss, running normalisation."""

from nervenet_jax.ppo.losses import LossConfig, gae, ppo_loss
from nervenet_jax.ppo.normalizer import (
           RunningStats,
           init_stats,
           normalize,
           pool_stats,
           update_stats,
)

__all__ = ["LossConfig", "RunningStats", "gae", "init_stats", "normalize", "pool_stats",
           "ppo_loss", "update_stats"]
